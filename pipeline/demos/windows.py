"""Windows over a concatenated time axis: H past steps and a chunk of C future actions.

Shape legend: W windows, H history steps, C action chunk length. Indices are global frame indices
into the store's time axis; a window never crosses an episode boundary. Before an episode's first
frame the history repeats that frame; past its last step the chunk repeats the last action, and the
`*_valid` masks say which entries are real.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from pipeline.errors import InputError


@dataclass(frozen=True)
class Windows:
    """A batch of windows, as global indices into the time axis."""

    obs_index: np.ndarray  # (W, H) int64, oldest first; the last column is the current step
    obs_valid: np.ndarray  # (W, H) bool, False where the history was padded
    action_index: np.ndarray  # (W, C) int64, the current step first
    action_valid: np.ndarray  # (W, C) bool, False where the chunk ran past the episode end
    episode: np.ndarray  # (W,) int64, position of the episode in the store's episode table


class WindowSampler:
    """Every step of the selected episodes as the current step of one window."""

    def __init__(
        self,
        starts: np.ndarray,
        lengths: np.ndarray,
        history: int,
        chunk: int,
        episodes: np.ndarray | None = None,
    ) -> None:
        """Build the sampler.

        Args:
            starts: (E,) first global frame index of each episode.
            lengths: (E,) number of frames of each episode.
            history: H, number of observation steps per window (>= 1).
            chunk: C, number of future actions per window (>= 1).
            episodes: positions of the episodes to draw windows from; all when None.
        """
        if history < 1 or chunk < 1:
            raise InputError(
                f"history and chunk must be >= 1, got history={history}, chunk={chunk}"
            )
        self.starts = np.asarray(starts, dtype=np.int64)
        self.lengths = np.asarray(lengths, dtype=np.int64)
        if self.starts.shape != self.lengths.shape:
            raise InputError("starts and lengths must have the same shape")
        self.history = history
        self.chunk = chunk
        selected = np.arange(len(self.starts)) if episodes is None else np.asarray(episodes)
        if selected.size and (selected.min() < 0 or selected.max() >= len(self.starts)):
            raise IndexError(f"episode positions must lie in [0, {len(self.starts)})")
        self.selected = selected.astype(np.int64)
        self._episode_of = np.repeat(self.selected, self.lengths[self.selected])
        offsets = [np.arange(n) for n in self.lengths[self.selected]]
        self._offset = np.concatenate(offsets) if offsets else np.zeros(0, np.int64)

    def __len__(self) -> int:
        return len(self._episode_of)

    def __getitem__(self, i: int | np.ndarray) -> Windows:
        return self.windows(np.atleast_1d(np.asarray(i, dtype=np.int64)))

    def windows(self, i: np.ndarray) -> Windows:
        """The windows whose current steps are sampler positions `i` (W,)."""
        if i.size and (i.min() < -len(self) or i.max() >= len(self)):
            raise IndexError(f"window index out of range for {len(self)} windows")
        episode = self._episode_of[i]
        offset = self._offset[i]
        start, length = self.starts[episode], self.lengths[episode]
        past = offset[:, None] + np.arange(-self.history + 1, 1)[None, :]
        future = offset[:, None] + np.arange(self.chunk)[None, :]
        return Windows(
            obs_index=start[:, None] + np.clip(past, 0, None),
            obs_valid=past >= 0,
            action_index=start[:, None] + np.minimum(future, length[:, None] - 1),
            action_valid=future < length[:, None],
            episode=episode,
        )
