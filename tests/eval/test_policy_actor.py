"""The rollout actor encodes only the frames a policy reads: an open-loop ACT over a stateless
encoder is encoded at its planning steps alone, with the same actions as encoding every step."""

from __future__ import annotations

import numpy as np
import pytest

from pipeline.eval.rollout import PolicyActor
from pipeline.eval.workers import Observation
from pipeline.policies.runner import PolicyRunner
from tests.policies.test_policies import bundle_for, small


class CountingEncoder:
    """A stateless frozen encoder (a fixed projection of the mean colour) that counts frames."""

    token_shape = (1, 32)
    needs_segmentation = False

    def __init__(self, stateful: bool = False) -> None:
        self.stateful, self.frames = stateful, 0
        self._proj = np.random.default_rng(1).normal(size=(3, 32)).astype(np.float32)

    def reset(self, n_streams: int) -> None:
        pass

    def restart(self, streams) -> None:
        pass

    def encode(self, frames, seg=None, streams=None) -> np.ndarray:
        self.frames += len(frames)
        return (frames.mean(axis=(1, 2)) @ self._proj)[:, None]


def observations(rng: np.random.Generator, n: int) -> list[Observation]:
    frames = [{"cam": rng.integers(0, 255, (8, 8, 3)).astype(np.float32)} for _ in range(n)]
    proprio = rng.normal(size=(n, 4)).astype(np.float32)
    return [Observation(f, None, p, np.zeros(3)) for f, p in zip(frames, proprio, strict=True)]


def run(cfg, encoder: CountingEncoder, steps: int = 7) -> np.ndarray:
    actor = PolicyActor(PolicyRunner(bundle_for(cfg)), encoder, ("cam",))
    actor.reset(2)
    rng = np.random.default_rng(0)
    tasks = ["press the button", "open the drawer"]
    acts = [actor.act(observations(rng, 2), tasks, [0, 1]) for _ in range(steps)]
    actor.restart([1])
    acts.append(actor.act(observations(rng, 1), tasks[1:], [1]))
    return np.concatenate([np.stack(a) for a in acts])


def test_open_loop_act_encodes_only_its_planning_steps():
    cfg = small("act", "global", views=1, chunk_size=5, n_action_steps=3)
    lazy, every = CountingEncoder(), CountingEncoder(stateful=True)
    np.testing.assert_array_equal(run(cfg, lazy), run(cfg, every))
    assert every.frames == 2 * 7 + 1
    assert lazy.frames == 2 * 3 + 1  # steps 0, 3 and 6 of both envs, then env 1's new episode


@pytest.mark.parametrize("policy, kw", [
    ("act", {"chunk_size": 4, "n_action_steps": 1, "temporal_ensemble_coeff": 0.01}),
    ("baku", {}),
])  # fmt: skip
def test_policies_that_read_every_step_are_encoded_every_step(policy, kw):
    encoder = CountingEncoder()
    run(small(policy, "global", views=1, **kw), encoder)
    assert encoder.frames == 2 * 7 + 1
