"""The encode stage's episodes computed by Ray actors, one frozen encoder each.

Every actor opens the demo store by path (on a cluster each node pulls it from the DVC remote, or
reads a shared folder) and returns one episode's arrays at a time; the driver writes them into the
store in episode order through the same atomic, resumable writer as a local run, so the store is
byte-for-byte the one a local run with the same thread count makes. A crashed actor is restarted
and its episode retried once; past that the stage stops with the partial store left hidden and
resumable, never in place.
"""

from __future__ import annotations

import os
from collections.abc import Iterator
from pathlib import Path

import numpy as np

from pipeline.encoders.base import EncoderOptions
from pipeline.features.encode import EpisodeEncoder
from pipeline.scale.ray_cluster import connect, start_actors, worker_failed


class EpisodeEncoderActor:
    """One frozen encoder and the demo store it reads (the body of a Ray actor)."""

    def __init__(
        self,
        cwd: str,
        demo_path: str,
        family: str,
        options: EncoderOptions,
        batch_size: int,
        threads: int,
    ) -> None:
        import torch

        os.chdir(cwd)  # relative weight and checkpoint paths resolve as in the driver
        from pipeline.demos.reader import DemoStore
        from pipeline.zoo import build_encoder

        torch.set_num_threads(max(1, threads))
        self.demos = DemoStore(Path(demo_path))
        self.encoder = build_encoder(family, options)
        if torch.cuda.is_available() and hasattr(self.encoder, "to"):
            self.encoder.to("cuda")  # Ray sets CUDA_VISIBLE_DEVICES to the GPU it gave
        self.batch_size = batch_size
        self.with_masks = getattr(self.encoder, "mask_shape", None) is not None

    def encode(self, episode: int) -> dict[str, np.ndarray]:
        """One episode's arrays, as `encode_episode` makes them."""
        from pipeline.features.encode import encode_episode

        window = self.demos.episode_slice(episode)
        return encode_episode(self.demos, self.encoder, window, self.batch_size, self.with_masks)


def ray_episodes(
    demo_path: Path,
    family: str,
    options: EncoderOptions,
    batch_size: int,
    threads: int,
    workers: int,
    address: str = "",
    actor_class: type = EpisodeEncoderActor,
) -> EpisodeEncoder:
    """An `EpisodeEncoder` over `workers` Ray actors (GPU each where the cluster has them) of
    `actor_class` (an `EpisodeEncoderActor`)."""

    def run(episodes: list[int]) -> Iterator[dict[str, np.ndarray]]:
        if not episodes:
            return
        ray = connect(address)
        from ray.util import ActorPool

        args = (os.getcwd(), str(Path(demo_path).resolve()), family, options, batch_size, threads)
        actors = start_actors(ray, actor_class, min(workers, len(episodes)), *args)
        pool = ActorPool(actors)
        try:
            yield from pool.map(lambda actor, e: actor.encode.remote(e), episodes)
        except ray.exceptions.RayError as error:
            raise worker_failed("encode", error) from None
        finally:
            for actor in actors:
                ray.kill(actor)

    return run
