"""Evaluation by live rollouts: env workers, the rollout loop, metrics with uncertainty."""
