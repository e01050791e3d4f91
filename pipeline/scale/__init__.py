"""Scale-out on existing engines: Ray for encode and rollouts, torchrun for training."""
