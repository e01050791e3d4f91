import numpy as np
import pytest

from pipeline.demos.windows import WindowSampler

STARTS = np.array([0, 5, 8])
LENGTHS = np.array([5, 3, 4])


def test_one_window_per_frame_of_selected_episodes():
    assert len(WindowSampler(STARTS, LENGTHS, 2, 3)) == 12
    assert len(WindowSampler(STARTS, LENGTHS, 2, 3, episodes=np.array([1, 2]))) == 7


def test_history_pads_with_first_frame_and_marks_padding():
    w = WindowSampler(STARTS, LENGTHS, history=3, chunk=2)[5]  # first frame of episode 1
    assert w.obs_index.tolist() == [[5, 5, 5]]
    assert w.obs_valid.tolist() == [[False, False, True]]


def test_chunk_pads_with_last_action_and_never_crosses_episodes():
    w = WindowSampler(STARTS, LENGTHS, history=2, chunk=4)[6]  # second frame of episode 1
    assert w.obs_index.tolist() == [[5, 6]]
    assert w.action_index.tolist() == [[6, 7, 7, 7]]
    assert w.action_valid.tolist() == [[True, True, False, False]]
    assert w.episode.tolist() == [1]


def test_every_window_stays_inside_its_episode():
    sampler = WindowSampler(STARTS, LENGTHS, history=4, chunk=6)
    w = sampler.windows(np.arange(len(sampler)))
    lo = STARTS[w.episode][:, None]
    hi = (STARTS + LENGTHS)[w.episode][:, None]
    assert ((w.obs_index >= lo) & (w.obs_index < hi)).all()
    assert ((w.action_index >= lo) & (w.action_index < hi)).all()
    assert (w.obs_index[:, -1] == w.action_index[:, 0]).all()


@pytest.mark.parametrize("history,chunk", [(0, 1), (1, 0)])
def test_bad_sizes(history, chunk):
    with pytest.raises(ValueError, match="must be >= 1"):
        WindowSampler(STARTS, LENGTHS, history, chunk)


def test_index_out_of_range():
    with pytest.raises(IndexError):
        WindowSampler(STARTS, LENGTHS, 1, 1)[12]
