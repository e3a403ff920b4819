"""Robot assets: find them inside the installed ManiSkill wheel, convert, cache.

Nothing is ever downloaded. Derived files live under the cache root

    ``${RESBENCH_CACHE:-~/.cache/resbench}/assets/<hash>/``

where ``<hash>`` covers every input of the build (source file bytes, builder version,
parameters), so a changed input gives a new directory and a directory, once complete, never
changes. Each directory is built in a temporary sibling and renamed into place (``os.rename`` is
atomic on one file system), so concurrent builders and killed builds never leave a half-written
directory behind.
"""

from __future__ import annotations

import hashlib
import importlib.util
import os
import shutil
import tempfile
from pathlib import Path
from typing import Callable

#: Bump when the conversion code changes so that old cache entries are not reused.
CONVERTER_VERSION = "1"
#: Mesh formats PyBullet reads natively; everything else is converted to .obj.
PYBULLET_MESH_FORMATS = (".obj", ".stl")


class AssetNotFoundError(FileNotFoundError):
    """A robot asset that should ship with an installed package is missing."""


def cache_root() -> Path:
    """``${RESBENCH_CACHE:-~/.cache/resbench}/assets`` (not created)."""
    base = os.environ.get("RESBENCH_CACHE") or os.path.join(os.path.expanduser("~"), ".cache", "resbench")
    return Path(base) / "assets"


def maniskill_assets_dir() -> Path:
    """``mani_skill/assets`` inside the installed wheel, found without importing ``mani_skill``
    (importing it would import torch and sapien)."""
    spec = importlib.util.find_spec("mani_skill")
    if spec is None or not spec.submodule_search_locations:
        raise AssetNotFoundError(
            "the 'mani-skill' package is not installed; robot assets are read from its wheel "
            "(pip install mani-skill==3.0.1)")
    path = Path(list(spec.submodule_search_locations)[0]) / "assets"
    if not path.is_dir():
        raise AssetNotFoundError(f"mani_skill is installed but has no asset folder at {path}")
    return path


def maniskill_robot_file(relative: str) -> Path:
    """A file under ``mani_skill/assets/robots``, e.g. ``"panda/panda_v2.urdf"``."""
    path = maniskill_assets_dir() / "robots" / relative
    if not path.is_file():
        raise AssetNotFoundError(
            f"robot asset {relative!r} not found at {path}; the installed mani-skill wheel "
            "should contain it (expected mani-skill==3.0.1)")
    return path


def content_hash(*parts: bytes | str) -> str:
    """16-hex-digit SHA-256 over ``parts`` (each length-prefixed, so concatenations differ)."""
    h = hashlib.sha256()
    for part in parts:
        data = part.encode() if isinstance(part, str) else part
        h.update(len(data).to_bytes(8, "little"))
        h.update(data)
    return h.hexdigest()[:16]


def cached_dir(key: str, build: Callable[[Path], None]) -> Path:
    """``cache_root()/key``, built by ``build(tmp_dir)`` on first use and renamed into place.

    ``build`` receives an empty temporary directory on the same file system and fills it. If
    another process finishes first, its directory is used and ours is discarded.
    """
    final = cache_root() / key
    if final.is_dir():
        return final
    final.parent.mkdir(parents=True, exist_ok=True)
    tmp = Path(tempfile.mkdtemp(prefix=f".{key}.", dir=final.parent))
    try:
        build(tmp)
        try:
            os.rename(tmp, final)
        except OSError:
            if not final.is_dir():  # not a lost race: a real error
                raise
    finally:
        if tmp.exists():
            shutil.rmtree(tmp, ignore_errors=True)
    return final


def convert_mesh_to_obj(src: Path, dst: Path) -> None:
    """Write ``src`` (any trimesh-readable format, e.g. .glb/.dae) as a single-mesh .obj.

    Scene graphs are flattened with their node transforms applied, so the .obj vertices are in
    the same frame as the source file's (checked for the Panda: visual and collision meshes
    have the same bounds).
    """
    import trimesh

    mesh = trimesh.load(str(src), force="mesh", process=False)
    if not isinstance(mesh, trimesh.Trimesh) or len(mesh.faces) == 0:
        raise ValueError(f"cannot convert {src}: trimesh found no triangles in it")
    dst.parent.mkdir(parents=True, exist_ok=True)
    # drop textures/material files: the .obj is for geometry; colour comes from the URDF
    trimesh.Trimesh(mesh.vertices, mesh.faces, process=False).export(str(dst), file_type="obj")


def pybullet_readable_mesh(path: str | Path) -> Path:
    """``path`` itself if PyBullet reads its format, else a cached .obj conversion of it."""
    path = Path(path).resolve()
    if not path.is_file():
        raise FileNotFoundError(f"mesh file not found: {path}")
    if path.suffix.lower() == ".obj":
        return path
    key = "mesh-" + content_hash(CONVERTER_VERSION, path.suffix.lower(), path.read_bytes())
    out = cached_dir(key, lambda tmp: convert_mesh_to_obj(path, tmp / "mesh.obj"))
    return out / "mesh.obj"
