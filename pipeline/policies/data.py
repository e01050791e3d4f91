"""Training batches for the policy, drawn from cached features held in RAM.

Every history step of a window predicts its own chunk (as BAKU trains every action token);
padded history steps and chunk entries past the episode end are masked out of the loss.
Shape legend: T frames, V views, N tokens, D dim, P proprio, A action, E text dim,
B batch, H history, C chunk.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import torch

from pipeline.demos.reader import DemoStore
from pipeline.demos.windows import WindowSampler
from pipeline.errors import InputError
from pipeline.features.reader import FeatureStore
from pipeline.policies.normalize import Normalizer


@dataclass
class PolicyData:
    """Everything a policy trains on, in RAM."""

    tokens: np.ndarray | None  # (T, V, N, D) float16; None for the blind policy
    proprio: np.ndarray  # (T, P) float32, raw
    actions: np.ndarray  # (T, A) float32, raw
    frame_task: np.ndarray  # (T,) task id
    starts: np.ndarray  # (E,)
    lengths: np.ndarray  # (E,)
    episode_task: np.ndarray  # (E,) task id
    instructions: list[str]  # one per task id
    cameras: tuple[str, ...] = ()  # the views, in token order


def load_policy_data(demos: DemoStore, features: FeatureStore | None) -> PolicyData:
    """Read proprio and actions from the demo store and tokens from its feature store."""
    if features is not None:
        if features.source != demos.fingerprint:
            raise InputError(
                f"{features.path} was computed from another demo store than {demos.path}; "
                "re-run the encode stage"
            )
        tokens = features.load()
    else:
        tokens = None
    instructions = [demos.attrs["instructions"][t] for t in demos.tasks]
    return PolicyData(
        tokens=tokens,
        proprio=demos.array("proprio")[:].astype(np.float32),
        actions=demos.array("action")[:].astype(np.float32),
        frame_task=demos.task_ids(),
        starts=demos.episodes["start"],
        lengths=demos.episodes["length"],
        episode_task=demos.episodes["task_id"],
        instructions=instructions,
        cameras=tuple(demos.cameras),
    )


def split_episodes(
    episode_task: np.ndarray, val_fraction: float, seed: int
) -> tuple[np.ndarray, np.ndarray]:
    """Per task, hold out `val_fraction` of the episodes (at least one when it has two or more)."""
    rng = np.random.default_rng(seed)
    train, val = [], []
    for task in np.unique(episode_task):
        picks = rng.permutation(np.flatnonzero(episode_task == task))
        n_val = int(round(val_fraction * len(picks)))
        n_val = min(max(n_val, 1 if val_fraction > 0 and len(picks) > 1 else 0), len(picks) - 1)
        val.extend(picks[:n_val])
        train.extend(picks[n_val:])
    return np.sort(np.array(train, dtype=np.int64)), np.sort(np.array(val, dtype=np.int64))


class BatchSampler:
    """Random windows of the chosen episodes as torch tensors."""

    def __init__(
        self,
        data: PolicyData,
        episodes: np.ndarray,
        history: int,
        chunk: int,
        proprio_norm: Normalizer,
        action_norm: Normalizer,
        task_embeddings: np.ndarray,
    ) -> None:
        self.data, self.history, self.chunk = data, history, chunk
        self.windows = WindowSampler(data.starts, data.lengths, history, chunk, episodes)
        self.nproprio = proprio_norm(data.proprio)
        self.nactions = action_norm(data.actions)
        self.task_embeddings = task_embeddings.astype(np.float32)

    def __len__(self) -> int:
        return len(self.windows)

    def batch(self, index: np.ndarray) -> dict[str, torch.Tensor]:
        """The windows at sampler positions `index` (B,)."""
        w = self.windows.windows(index)
        end = (self.data.starts + self.data.lengths - 1)[w.episode]  # (B,)
        future = w.obs_index[:, :, None] + np.arange(self.chunk)  # (B, H, C)
        valid = (future <= end[:, None, None]) & w.obs_valid[:, :, None]
        target = self.nactions[np.minimum(future, end[:, None, None])]  # (B, H, C, A)
        out = {
            "proprio": torch.from_numpy(self.nproprio[w.obs_index]),
            "task": torch.from_numpy(
                self.task_embeddings[self.data.frame_task[w.obs_index[:, -1]]]
            ),
            "target": torch.from_numpy(target),
            "valid": torch.from_numpy(valid),
        }
        if self.data.tokens is not None:
            out["tokens"] = torch.from_numpy(self.data.tokens[w.obs_index].astype(np.float32))
        return out

    def sample(self, batch_size: int, rng: np.random.Generator) -> dict[str, torch.Tensor]:
        """A random batch of `batch_size` windows."""
        return self.batch(rng.integers(0, len(self.windows), batch_size))
