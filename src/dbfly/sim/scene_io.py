"""Serving procedural episodes' images from their scene.json (lazy rendering)."""
from __future__ import annotations

from functools import lru_cache
from pathlib import Path

import numpy as np

from ..data.errors import DatasetError
from ..data.validate import read_json
from .world import World


@lru_cache(maxsize=64)
def load_scene(scene_path: str) -> tuple[World, dict]:
    """(world, metadata) of a scene.json; cached since every frame of an episode shares it.

    A missing, truncated or malformed file is a DatasetError naming it."""
    d = read_json(Path(scene_path))
    if not isinstance(d, dict):
        raise DatasetError("expected a scene object", scene_path, "bad_format")
    meta = {k: d.pop(k) for k in ("target_object_id", "scene_name") if k in d}
    try:
        return World.from_dict(d), meta
    except (KeyError, TypeError, ValueError) as e:
        raise DatasetError(f"not a valid scene ({type(e).__name__}: {e})", scene_path, "bad_format") from None


def scene_renderer(size: int = 128):
    """fn(scene_path, position, orientation_xyzw) -> (front, down) RGB uint8, for the reader; through the
    installed render store (dbfly.sim.render_store) when there is one."""
    from .render import render_views
    from .render_store import active_render_store

    def views(scene_path, position, orientation_xyzw):
        world, _ = load_scene(str(scene_path))
        return render_views(world, (np.asarray(position, float), np.asarray(orientation_xyzw, float)), size=size)

    def render(scene_path, position, orientation_xyzw):
        store = active_render_store()
        if store is not None:
            (front, _), (down, _) = store.views(scene_path, position, orientation_xyzw, size,
                                                lambda: views(scene_path, position, orientation_xyzw))
            return front, down
        front, down = views(scene_path, position, orientation_xyzw)
        return front.rgb, down.rgb

    return render


def install_renderer(size: int = 128, store: "str | None" = None) -> None:
    """The dataset reader renders procedural episodes' views at `size` (scene.json beside them), kept in the
    render store at `store` (a folder; None: rendered every time)."""
    from ..data.uav_vln_fov import set_scene_renderer
    from .render_store import RenderStore, set_render_store

    set_scene_renderer(scene_renderer(size))
    set_render_store(RenderStore(store) if store else None)


def start_visibility(episode, size: int = 128) -> bool | None:
    """Is the target's object mask in the start front or down view? None without a scene."""
    from .render import render_views

    path = episode.extras.get("scene_path")
    if not path:
        return None
    world, meta = load_scene(str(path))
    oid = meta.get("target_object_id")
    if oid is None:
        return None
    front, down = render_views(world, (episode.positions[0], episode.orientations[0]), size=size)
    return bool(np.any(front.object_id == oid) or np.any(down.object_id == oid))
