"""Where distractors may go: seeded rejection sampling over the suite's table layout.

The layout (`Tabletop.layout`) holds the hand -> object -> goal path, the origins of the task's
bodies and the footprints of their geoms; a spot is accepted when it keeps clear of all of them
and of the distractors already placed. Shape legend: G task geoms, K task bodies, 2 = xy.
"""

from __future__ import annotations

import numpy as np

from pipeline.envs.tabletop import Layout

GEOM_CLEARANCE = 0.04  # from the footprint of any task geom, beyond the distractor's radius
GAP = 0.02  # between two distractors, beyond their radii


def path_distance(xy: np.ndarray, path: np.ndarray) -> float:
    """Distance in the plane from `xy` (2,) to the polyline `path` (P, 2)."""
    best = float(np.min(np.linalg.norm(path - xy, axis=1)))
    for a, b in zip(path[:-1], path[1:], strict=True):
        ab = b - a
        t = float(np.clip(np.dot(xy - a, ab) / max(float(np.dot(ab, ab)), 1e-12), 0.0, 1.0))
        best = min(best, float(np.linalg.norm(a + t * ab - xy)))
    return best


def point_distance(xy: np.ndarray, points: np.ndarray) -> float:
    """Distance in the plane from `xy` (2,) to the nearest of `points` (K, 2); inf if none."""
    return float(np.min(np.linalg.norm(points - xy, axis=1))) if len(points) else float("inf")


def box_distance(xy: np.ndarray, boxes: np.ndarray) -> float:
    """Distance in the plane from `xy` (2,) to the nearest of `boxes` (G, 2, 2); inf if none."""
    if len(boxes) == 0:
        return float("inf")
    outside = np.maximum(np.abs(xy - boxes[:, 0]) - boxes[:, 1], 0.0)
    return float(np.min(np.linalg.norm(outside, axis=1)))


def accepts(
    xy: np.ndarray,
    radius: float,
    layout: Layout,
    band: tuple[float, float],
    placed: list[tuple[np.ndarray, float]],
) -> bool:
    """Whether a distractor of `radius` fits at `xy`, `band` (low, high) away from the task path."""
    to_path = path_distance(xy, layout.path) - radius
    if not max(band[0], layout.clearance) <= to_path <= band[1]:
        return False
    if point_distance(xy, layout.bodies) < radius + layout.clearance:
        return False
    if box_distance(xy, layout.boxes) < radius + GEOM_CLEARANCE:
        return False
    return all(np.linalg.norm(xy - p) >= radius + r + GAP for p, r in placed)


def sample_spots(
    rng: np.random.Generator,
    radii: tuple[float, ...],
    layout: Layout,
    band: tuple[float, float],
    tries: int = 1000,
) -> list[np.ndarray | None]:
    """An xy spot per radius, in order, by rejection sampling; None where none was found."""
    placed: list[tuple[np.ndarray, float]] = []
    spots: list[np.ndarray | None] = []
    for radius in radii:
        (x0, x1), (y0, y1) = layout.area
        candidates = rng.uniform((x0, y0), (x1, y1), (tries, 2))
        spot = next((c for c in candidates if accepts(c, radius, layout, band, placed)), None)
        if spot is not None:
            placed.append((spot, radius))
        spots.append(spot)
    return spots
