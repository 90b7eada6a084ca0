"""Rendered views kept on disk, so that the jobs of a study render each training state once (issue 12, item 3).

Before its first step a job renders the front and down views of every training state from its scene.json, and with
``train.grounding`` the object-id masks of the same views: ~100 s of a default job on 2 cores, and the same states
in every job on one benchmark (the sample draw is fixed by ``data.sampling_seed``). A :class:`RenderStore` keeps
each state's (RGB, object id) pair of views under a key of everything the pixels depend on: the scene file's bytes,
the pose, the render size and the source of the simulator package (any change to the renderer's code is a new
key). So a hit is the same array, bit for bit, that rendering gives. Entries are written to a temporary file and
renamed, so concurrent jobs never see half a file; an unreadable entry is an error that names it.

``data.render_store`` (procedural benchmarks; default ``${paths.cache_dir}/renders``, null: off) installs one for
the dataset reader and the grounding labels. Counts of what was loaded and what was rendered go into the run's
prefetch report. Remove the folder to reclaim its space (~29 KB a state).
"""
from __future__ import annotations

import hashlib
import os
import tempfile
import zipfile
from functools import lru_cache
from pathlib import Path

import numpy as np

from ..data.errors import DatasetError

__all__ = ["RenderStore", "active_render_store", "render_key", "set_render_store", "source_digest"]

_KEYS = ("front_rgb", "front_id", "down_rgb", "down_id")


@lru_cache(maxsize=1)
def source_digest() -> str:
    """A digest of the simulator package's modules: the renderer's code is part of every key."""
    h = hashlib.sha256()
    for p in sorted(Path(__file__).resolve().parent.glob("*.py")):
        h.update(p.name.encode() + b"\0" + p.read_bytes())
    return h.hexdigest()[:16]


@lru_cache(maxsize=4096)
def _file_digest(path: str, mtime_ns: int, size: int) -> str:  # noqa: ARG001 - the stat is the cache's key
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


def render_key(scene_path, position, orientation_xyzw, size: int) -> str:
    """The key of one state's views: scene bytes, pose (float64), render size and the simulator's source."""
    st = os.stat(scene_path)
    h = hashlib.sha256()
    h.update(source_digest().encode())
    h.update(_file_digest(str(scene_path), st.st_mtime_ns, st.st_size).encode())
    h.update(np.asarray(position, np.float64).reshape(3).tobytes())
    h.update(np.asarray(orientation_xyzw, np.float64).reshape(4).tobytes())
    h.update(int(size).to_bytes(4, "little"))
    return h.hexdigest()[:40]


class RenderStore:
    """(front, down) views of states, each as (RGB uint8 (H, W, 3), object id int32 (H, W)), rendered once."""

    def __init__(self, root: "str | os.PathLike"):
        self.root = Path(root)
        self.counts = {"loaded": 0, "rendered": 0}  # this process's; the prefetch sums its workers'

    def path(self, key: str) -> Path:
        return self.root / key[:2] / f"{key}.npz"

    def views(self, scene_path, position, orientation_xyzw, size: int, render):
        """((front rgb, front id), (down rgb, down id)) of the state: from the store, or `render()` (the caller's
        ``render_views`` of that state: (front, down) RenderOutput) written into it."""
        p = self.path(render_key(scene_path, position, orientation_xyzw, size))
        if p.exists():
            try:
                with np.load(p) as z:
                    a = [z[k] for k in _KEYS]
            except (OSError, ValueError, KeyError, EOFError, zipfile.BadZipFile) as e:
                raise DatasetError(f"unreadable render store entry ({type(e).__name__}: {e}); delete it, or set "
                                   "data.render_store=null", str(p), "bad_format") from None
            self.counts["loaded"] += 1
            return (a[0], a[1]), (a[2], a[3])
        front, down = render()
        arrays = dict(front_rgb=front.rgb, front_id=front.object_id.astype(np.int32),
                      down_rgb=down.rgb, down_id=down.object_id.astype(np.int32))
        p.parent.mkdir(parents=True, exist_ok=True)
        fd, tmp = tempfile.mkstemp(dir=p.parent, suffix=".tmp")
        try:
            with os.fdopen(fd, "wb") as f:
                np.savez_compressed(f, **arrays)
            os.replace(tmp, p)  # atomic: a concurrent job sees the whole entry or none
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        self.counts["rendered"] += 1
        return (arrays["front_rgb"], arrays["front_id"]), (arrays["down_rgb"], arrays["down_id"])


_ACTIVE: "RenderStore | None" = None


def set_render_store(store: "RenderStore | None") -> "RenderStore | None":
    """Install the store that the reader's renderer and the grounding labels use; returns the previous one."""
    global _ACTIVE
    previous, _ACTIVE = _ACTIVE, store
    return previous


def active_render_store() -> "RenderStore | None":
    return _ACTIVE
