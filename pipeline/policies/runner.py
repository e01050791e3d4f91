"""Acting in closed loop: a history buffer and a chunk queue per environment, batched.

At each step the policy predicts a chunk of C actions; the action executed at step t averages
every prediction made for t by the chunks of steps t-C+1 .. t, weighted exp(-0.01 i) with i = 0
for the oldest (the temporal aggregation of ACT and BAKU).
Shape legend: B environments, H history, V views, N tokens, D dim, P proprio, C chunk, A action.
"""

from __future__ import annotations

import numpy as np
import torch

from pipeline.errors import InputError, UnknownNameError
from pipeline.policies.checkpoint import PolicyBundle

AGGREGATION_K = 0.01


class PolicyRunner:
    """Turns a `PolicyBundle` into `reset(n)` / `act(tokens, proprio, instructions)`."""

    def __init__(self, bundle: PolicyBundle, aggregate: bool = True) -> None:
        self.bundle = bundle
        self.cfg = bundle.model.cfg
        self.aggregate = aggregate
        self._task_index = {text: i for i, text in enumerate(bundle.instructions)}
        self.reset(1)

    def reset(self, n_envs: int) -> None:
        """New episodes in all `n_envs` environments: clear histories and chunk queues."""
        self.n = n_envs
        self.steps = 0
        self._tokens: list[np.ndarray] = []
        self._proprio: list[np.ndarray] = []
        self._chunks = np.zeros(
            (n_envs, self.cfg.chunk, self.cfg.chunk, self.cfg.action_dim), np.float32
        )
        self._filled = np.zeros((n_envs, self.cfg.chunk), bool)  # which past chunks exist

    def _window(self, items: list[np.ndarray]) -> np.ndarray:
        """The last H entries, the first repeated where the episode is shorter: (B, H, ...)."""
        h = self.cfg.history
        padded = [items[0]] * max(0, h - len(items)) + items[-h:]
        return np.stack(padded, axis=1)

    def _task(self, instructions: list[str]) -> np.ndarray:
        unknown = sorted({t for t in instructions if t not in self._task_index})
        if unknown:
            raise UnknownNameError(
                f"the policy was not trained on {unknown}; it knows {self.bundle.instructions}"
            )
        return self.bundle.task_embeddings[[self._task_index[t] for t in instructions]]

    def act(
        self, tokens: np.ndarray | None, proprio: np.ndarray, instructions: list[str]
    ) -> np.ndarray:
        """(B, V, N, D) tokens (None if blind), (B, P) raw proprio -> (B, A) raw actions."""
        if len(proprio) != self.n:
            raise InputError(f"act got {len(proprio)} environments after reset({self.n})")
        if tokens is not None and self.cfg.kind != "blind":
            self._tokens.append(np.asarray(tokens, np.float32))
        self._proprio.append(self.bundle.proprio_norm(np.asarray(proprio, np.float32)))
        with torch.inference_mode():
            chunks = self.bundle.model(
                torch.from_numpy(self._window(self._tokens)) if self._tokens else None,
                torch.from_numpy(self._window(self._proprio)),
                torch.from_numpy(self._task(instructions)),
            )[:, -1].numpy()  # (B, C, A): the chunk of the current step
        self.steps += 1
        return self.bundle.action_norm.inverse(self._next(chunks))

    def _next(self, chunk: np.ndarray) -> np.ndarray:
        """Push the newest chunk and return the (aggregated) normalised action for now: (B, A)."""
        if not self.aggregate:
            return chunk[:, 0]
        self._chunks = np.roll(self._chunks, -1, axis=1)
        self._filled = np.roll(self._filled, -1, axis=1)
        self._chunks[:, -1], self._filled[:, -1] = chunk, True
        c = self.cfg.chunk
        # the chunk made i steps ago (slot c-1-i) predicts now at its offset i
        ages = np.arange(c - 1, -1, -1)  # slot j was made ages[j] steps ago
        predictions = self._chunks[:, np.arange(c), ages]  # (B, C, A), oldest first
        weights = np.exp(-AGGREGATION_K * np.arange(c))[None, :] * self._filled  # oldest weight 1
        return (predictions * weights[..., None]).sum(1) / weights.sum(1, keepdims=True)
