"""Acting in closed loop: a history buffer and a chunk queue per environment, batched.

With aggregation the policy predicts a chunk of C actions at each step; the action executed at
step t averages every prediction made for t by the chunks of steps t-C+1 .. t, weighted
exp(-k i) with i = 0 for the oldest (the temporal aggregation of ACT and BAKU; k is the policy's
`ensemble_coeff`). Without it, a chunk's first `replan_every` actions run open loop before the
next call (BAKU: 1, a call every step; ACT: its `n_action_steps`).
Shape legend: B environments, E of them acting now, H history, V views, N tokens, D dim,
P proprio, C chunk, A action.
"""

from __future__ import annotations

import numpy as np
import torch

from pipeline.errors import InputError, UnknownNameError
from pipeline.policies.checkpoint import PolicyBundle


class PolicyRunner:
    """Turns a `PolicyBundle` into `reset(n)` / `restart(envs)` / `act(tokens, proprio, ...)`.

    Each environment keeps its own history and chunk queue, so an environment can start a new
    episode while the others go on, and a call may act for any subset of the environments."""

    def __init__(self, bundle: PolicyBundle, aggregate: bool = True) -> None:
        self.bundle = bundle
        self.cfg = bundle.model.cfg
        self.aggregate = aggregate and self.cfg.ensemble_coeff is not None
        self.replan_every = 1 if self.aggregate else self.cfg.replan_every
        self._task_index = {text: i for i, text in enumerate(bundle.instructions)}
        self.reset(1)

    @property
    def instructions(self) -> list[str]:
        """The instructions the policy was trained on (it acts on these only)."""
        return self.bundle.instructions

    def reset(self, n_envs: int) -> None:
        """`n_envs` environments, all starting new episodes."""
        self.n = n_envs
        self._tokens: np.ndarray | None = None  # (B, H, V, N, D), made at the first tokens
        self._proprio: np.ndarray | None = None  # (B, H, P)
        self._chunks = np.zeros(
            (n_envs, self.cfg.chunk, self.cfg.chunk, self.cfg.action_dim), np.float32
        )
        self._filled = np.zeros((n_envs, self.cfg.chunk), bool)  # which past chunks exist
        self._plan = np.zeros((n_envs, self.cfg.chunk, self.cfg.action_dim), np.float32)
        self._age = np.zeros(n_envs, np.int64)  # steps taken from the plan
        self._fresh = np.ones(n_envs, bool)  # no step taken yet in the current episode

    def restart(self, envs: list[int]) -> None:
        """New episodes in `envs` only: clear their histories and chunk queues."""
        envs = self._check_envs(envs)
        self._fresh[envs] = True
        self._chunks[envs], self._filled[envs] = 0.0, False

    def due(self, envs: list[int] | None = None) -> np.ndarray:
        """(E,) bool: which of `envs` call the policy at their next `act` (the others take the
        next action of their open-loop plan)."""
        index = self._check_envs(envs)
        if self.replan_every == 1:
            return np.ones(len(index), bool)
        return self._fresh[index] | (self._age[index] >= self.replan_every)

    @property
    def reads_tokens_only_when_due(self) -> bool:
        """Whether tokens given at a step that is not due are never read: the policy sees the
        current step only and runs its plans open loop (ACT without temporal ensembling)."""
        return self.replan_every > 1 and self.cfg.history == 1

    def _check_envs(self, envs: list[int] | None) -> np.ndarray:
        index = np.arange(self.n) if envs is None else np.asarray(envs, dtype=np.int64)
        if index.size and (index.min() < 0 or index.max() >= self.n):
            raise InputError(f"envs {index.tolist()} outside 0..{self.n - 1} (reset({self.n}))")
        return index

    def _push(self, history: np.ndarray | None, envs: np.ndarray, x: np.ndarray) -> np.ndarray:
        """Append `x` (len(envs), ...) to each env's last-H window; a new episode's first entry
        fills its whole window (the first repeated where the episode is shorter than H)."""
        if history is None:
            history = np.zeros((self.n, self.cfg.history, *x.shape[1:]), np.float32)
        fresh = self._fresh[envs]
        rolled = np.roll(history[envs], -1, axis=1)
        rolled[:, -1] = x
        rolled[fresh] = x[fresh][:, None]
        history[envs] = rolled
        return history

    def _task(self, instructions: list[str]) -> np.ndarray:
        unknown = sorted({t for t in instructions if t not in self._task_index})
        if unknown:
            raise UnknownNameError(
                f"the policy was not trained on {unknown}; it knows {self.bundle.instructions}"
            )
        return self.bundle.task_embeddings[[self._task_index[t] for t in instructions]]

    def act(
        self,
        tokens: np.ndarray | None,
        proprio: np.ndarray,
        instructions: list[str],
        envs: list[int] | None = None,
    ) -> np.ndarray:
        """(E, V, N, D) tokens (None if blind), (E, P) raw proprio of the E environments `envs`
        (all of them when None) -> (E, A) raw actions."""
        index = self._check_envs(envs)
        if len(proprio) != len(index) or len(instructions) != len(index):
            raise InputError(f"act got {len(proprio)} observations and {len(instructions)} "
                             f"instructions for {len(index)} environments")  # fmt: skip
        if tokens is not None and self.cfg.kind != "blind":
            self._tokens = self._push(self._tokens, index, np.asarray(tokens, np.float32))
        norm = self.bundle.proprio_norm(np.asarray(proprio, np.float32))
        self._proprio = self._push(self._proprio, index, norm)
        task = self._task(instructions)
        if self.replan_every == 1:
            action = self._next(self._predict(index, task), index)
        else:
            due = self.due(index.tolist())
            if due.any():
                self._plan[index[due]], self._age[index[due]] = (
                    self._predict(index[due], task[due]),
                    0,
                )
            action = self._plan[index, self._age[index]]
            self._age[index] += 1
        self._fresh[index] = False
        return self.bundle.action_norm.inverse(action)

    def _predict(self, envs: np.ndarray, task: np.ndarray) -> np.ndarray:
        """The chunk of the current step for `envs`, from their histories: (E, C, A)."""
        seen = self._tokens[envs] if self._tokens is not None else None
        with torch.inference_mode():
            return self.bundle.model(
                torch.from_numpy(seen) if seen is not None else None,
                torch.from_numpy(self._proprio[envs]),
                torch.from_numpy(task),
            )[:, -1].numpy()

    def _next(self, chunk: np.ndarray, envs: np.ndarray) -> np.ndarray:
        """Push each env's newest chunk; return its (aggregated) normalised action now: (E, A)."""
        if not self.aggregate:
            return chunk[:, 0]
        queue, filled = (
            np.roll(self._chunks[envs], -1, axis=1),
            np.roll(self._filled[envs], -1, axis=1),
        )
        queue[:, -1], filled[:, -1] = chunk, True
        self._chunks[envs], self._filled[envs] = queue, filled
        c = self.cfg.chunk
        # the chunk made i steps ago (slot c-1-i) predicts now at its offset i
        ages = np.arange(c - 1, -1, -1)  # slot j was made ages[j] steps ago
        predictions = queue[:, np.arange(c), ages]  # (E, C, A), oldest first
        weights = np.exp(-self.cfg.ensemble_coeff * np.arange(c))[None, :] * filled  # oldest 1
        return (predictions * weights[..., None]).sum(1) / weights.sum(1, keepdims=True)
