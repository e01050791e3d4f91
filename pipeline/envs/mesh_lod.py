"""Lighter visual assets for the `light` render quality (and LIBERO's `fast`): decimated visual
meshes, smaller textures.

A software renderer spends its time on vertices; LIBERO's scanned and modelled meshes hold about
a million of them per scene, MetaWorld's Sawyer arm about 67 thousand faces. Every mesh drawn
only by visual geoms (no collision, so physics is untouched) is replaced before compile by a
quadric decimation of itself (`fast_simplification`), keeping `KEEP` of its faces (at least
`MIN_FACES`), with texture coordinates carried over from the nearest original face; 2-D image
textures over `MAX_TEXTURE` pixels a side are downscaled. Decimations are cached once per asset,
keyed by the file's hash, its scale and the settings, under `$MANIREP_CACHE` (default
`~/.cache/manirep`)/meshes.
Shape legend: V vertices, F faces, T texture coordinates, 3 = xyz (or a triangle's corners).
"""

from __future__ import annotations

import hashlib
import os
from functools import lru_cache
from pathlib import Path
from typing import Any

import mujoco
import numpy as np

KEEP = 0.08  # fraction of a mesh's faces kept
MIN_FACES = 400  # meshes with fewer faces than this are kept as they are
MAX_TEXTURE = 512  # pixels per side of a downscaled image texture
VERSION = 1  # bump when the decimation changes, so that cached results are redone


def cache_dir() -> Path:
    """Where decimated meshes are kept."""
    root = os.environ.get("MANIREP_CACHE") or Path.home() / ".cache" / "manirep"
    return Path(root) / "meshes"


def _compiled_mesh(path: str, scale: np.ndarray) -> dict[str, np.ndarray]:
    """The mesh as MuJoCo reads it, back in the file's own frame (MuJoCo recentres it)."""
    spec = mujoco.MjSpec()
    spec.add_mesh(name="m", file=path, scale=scale)
    spec.worldbody.add_geom(type=mujoco.mjtGeom.mjGEOM_MESH, meshname="m", contype=0,
                            conaffinity=0, group=1)  # fmt: skip
    model = spec.compile()
    vert = model.mesh_vert[: model.mesh_vertnum[0]].astype(np.float64)
    rot = np.zeros(9)
    mujoco.mju_quat2Mat(rot, model.mesh_quat[0])
    vert = vert @ rot.reshape(3, 3).T + model.mesh_pos[0]  # undo the recentring
    face = model.mesh_face[: model.mesh_facenum[0]].copy()
    n_tex = model.mesh_texcoordnum[0]
    texcoord = model.mesh_texcoord[model.mesh_texcoordadr[0] : model.mesh_texcoordadr[0] + n_tex]
    facetex = model.mesh_facetexcoord[: model.mesh_facenum[0]].copy() if n_tex else None
    return {"vert": vert, "face": face, "texcoord": texcoord.copy(), "facetex": facetex}


def _carry_texcoords(
    mesh: dict[str, np.ndarray], vert: np.ndarray, face: np.ndarray
) -> tuple[np.ndarray, np.ndarray]:
    """(3F, 2) texture coordinates of each new corner, from the nearest original face's affine
    map of position to texture coordinate, and (F, 3) their indices."""
    from scipy.spatial import cKDTree

    old = mesh["vert"][mesh["face"]]  # (F0, 3, 3)
    old_uv = mesh["texcoord"][mesh["facetex"]]  # (F0, 3, 2)
    nearest = cKDTree(old.mean(axis=1)).query(vert[face].mean(axis=1))[1]
    corners = vert[face]  # (F, 3, 3)
    a, b, c = (old[nearest, i] for i in range(3))
    # barycentric coordinates of each corner in its nearest original triangle's plane
    v0, v1 = b - a, c - a
    d00, d01, d11 = (v0 * v0).sum(-1), (v0 * v1).sum(-1), (v1 * v1).sum(-1)
    denom = np.where(np.abs(d00 * d11 - d01 * d01) < 1e-18, 1e-18, d00 * d11 - d01 * d01)
    uv = np.empty((*face.shape, 2))
    for k in range(3):
        v2 = corners[:, k] - a
        d20, d21 = (v2 * v0).sum(-1), (v2 * v1).sum(-1)
        beta = (d11 * d20 - d01 * d21) / denom
        gamma = (d00 * d21 - d01 * d20) / denom
        uvs = old_uv[nearest]
        uv[:, k] = (1 - beta - gamma)[:, None] * uvs[:, 0] + beta[:, None] * uvs[:, 1]
        uv[:, k] += gamma[:, None] * uvs[:, 2]
    return uv.reshape(-1, 2), np.arange(face.size, dtype=np.int32).reshape(face.shape)


def decimate(mesh: dict[str, np.ndarray]) -> dict[str, np.ndarray] | None:
    """The decimated mesh (vert, face and, if textured, texcoord, facetex); None to keep it."""
    import fast_simplification

    if len(mesh["face"]) < MIN_FACES:
        return None
    target = max(MIN_FACES, int(KEEP * len(mesh["face"])))
    # weld the corners MuJoCo keeps apart at texture seams, so that the surface is one piece
    welded, inverse = np.unique(np.round(mesh["vert"], 6), axis=0, return_inverse=True)
    faces = inverse.reshape(-1)[mesh["face"]]
    faces = faces[(faces[:, 0] != faces[:, 1]) & (faces[:, 1] != faces[:, 2])
                  & (faces[:, 0] != faces[:, 2])]  # fmt: skip
    vert, face = fast_simplification.simplify(
        welded.astype(np.float32), faces.astype(np.int64), 1.0 - target / len(faces)
    )
    if len(face) == 0:
        return None
    out = {"vert": vert.astype(np.float64), "face": face.astype(np.int32)}
    if mesh["facetex"] is not None:
        out["texcoord"], out["facetex"] = _carry_texcoords(mesh, out["vert"], out["face"])
    return out


def lod_mesh(path: str, scale: np.ndarray) -> dict[str, np.ndarray] | None:
    """The cached decimation of the mesh file at `path` read at `scale`; None to keep it."""
    digest = hashlib.sha256(Path(path).read_bytes())
    digest.update(np.asarray(scale, dtype=np.float64).tobytes())
    digest.update(f"{KEEP}-{MIN_FACES}-{VERSION}".encode())
    cached = cache_dir() / f"{digest.hexdigest()[:32]}.npz"
    if cached.exists():
        with np.load(cached, allow_pickle=False) as data:
            return {k: data[k] for k in data.files} if data.files else None
    result = decimate(_compiled_mesh(path, scale))
    cached.parent.mkdir(parents=True, exist_ok=True)
    partial = cached.with_suffix(f".{os.getpid()}.tmp.npz")
    np.savez(partial, **(result or {}))
    partial.replace(cached)  # atomic: a half-written cache file is never read
    return result


def visual_only_meshes(spec: mujoco.MjSpec) -> list[Any]:
    """The spec's file meshes that only visual geoms (no collision) draw."""
    users: dict[str, list[Any]] = {}
    for geom in spec.geoms:
        if geom.type == mujoco.mjtGeom.mjGEOM_MESH:
            users.setdefault(geom.meshname, []).append(geom)
    return [
        mesh
        for mesh in spec.meshes
        if mesh.file and mesh.name in users
        and all(g.contype == 0 and g.conaffinity == 0 for g in users[mesh.name])
    ]  # fmt: skip


def asset_path(spec: mujoco.MjSpec, file: str, folder: str, root: str | None = None) -> str:
    """`file` as an absolute path: MJCF resolves a relative asset file against the spec's
    `folder` (its meshdir or texturedir), itself relative to the model file's directory, or to
    `root` for a spec read from a string."""
    if os.path.isabs(file):
        return file
    return os.path.join(root or spec.modelfiledir or "", folder or "", file)


def _replace(mesh: Any, lod: dict[str, np.ndarray]) -> None:
    mesh.file = ""
    mesh.scale = [1.0, 1.0, 1.0]
    mesh.uservert = lod["vert"].reshape(-1).tolist()
    mesh.userface = lod["face"].reshape(-1).tolist()
    if "texcoord" in lod:
        mesh.usertexcoord = lod["texcoord"].reshape(-1).tolist()
        mesh.userfacetexcoord = lod["facetex"].reshape(-1).tolist()


@lru_cache(maxsize=128)
def _shrunk(path: str, modified_ns: int) -> tuple[int, int, bytes] | None:
    """(width, height, RGB bytes) of the image at `path` downscaled to `MAX_TEXTURE` a side, or
    None when it is that small already; kept per process (an env build used to decode every
    texture file again), keyed by the file's modification time."""
    from PIL import Image

    with Image.open(path) as image:
        rgb = image.convert("RGB")
        if max(rgb.size) <= MAX_TEXTURE:
            return None
        factor = MAX_TEXTURE / max(rgb.size)
        small = rgb.resize((max(1, round(rgb.width * factor)), max(1, round(rgb.height * factor))))
    return small.width, small.height, np.asarray(small, dtype=np.uint8).tobytes()


def _shrink_texture(texture: Any, path: str) -> None:
    shrunk = _shrunk(path, os.stat(path).st_mtime_ns)
    if shrunk is None:
        return
    texture.file = ""
    texture.width, texture.height, texture.nchannel = shrunk[0], shrunk[1], 3
    texture.data = shrunk[2]


def lighten(spec: mujoco.MjSpec, root: str | None = None) -> int:
    """Swap the spec's visual-only meshes for their decimations and shrink its image textures;
    returns how many meshes were decimated. `root`: where relative asset files are, for a spec
    read from a string (default: the model file's directory)."""
    decimated = 0
    for mesh in visual_only_meshes(spec):
        path = asset_path(spec, str(mesh.file), spec.meshdir, root)
        lod = lod_mesh(path, np.asarray(mesh.scale))
        if lod is not None:
            _replace(mesh, lod)
            decimated += 1
    for texture in spec.textures:
        if texture.file and texture.type == mujoco.mjtTexture.mjTEXTURE_2D:
            _shrink_texture(texture, asset_path(spec, str(texture.file), spec.texturedir, root))
    return decimated
