"""Scale-out on existing engines: Ray for encode and rollouts, torchrun for training.

The names the config dataclasses check live here, free of torch and Ray, so reading params stays
light; the engines are imported only by the modules that use them.
"""

LAUNCHERS = ("python", "torchrun")
"""How the train and pretrain stages start: one process, or `nproc` under torchrun."""
