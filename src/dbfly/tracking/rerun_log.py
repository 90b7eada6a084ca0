"""Rerun recordings of flown episodes: one `.rrd` file per evaluated episode.

Each call to `record_episode` opens its own `rr.RecordingStream` (never the global one)
with a file sink, logs the episode and closes the file before returning, so episodes may be
recorded from several threads or processes at once. The file is written under a temporary
name and renamed when complete: a reader never sees half a recording.

Layout (world frame NED; `world` carries `ViewCoordinates.FRD`, right-handed, z down):
  static  world/ground                 Mesh3D quad at z = 0 textured with the ground regions
          world/obstacles              Boxes3D, label = category, class id per category
          world/objects/distractors    Boxes3D, label = "colour category"
          world/objects/labels         one labelled point per distractor object
          world/objects/target         Boxes3D of the target object (if one is at `target`)
          world/target                 Points3D at the record's target, labelled
          world/target/bounds          highlight box around the target object
          world/path/flown, .../expert LineStrips3D (blue / orange)
          world/path/poses             Points3D of the logged poses (start green, end red)
          episode                      TextDocument: instruction and outcome
  step t  world/uav                    Transform3D (pose the policy saw), children body/axes/label
          world/path/step              the segment flown during step t
          world/waypoints/points|line  predicted waypoints, body -> world
          images/front, images/down    Image (the observation at step t)
          decision                     TextDocument with every decision field
          log                          TextLog, one line per step (WARN when parsing failed)
          plots/distance               Scalars: distance to the target after step t
The instruction and outcome are also recording properties (`send_property("episode", ...)`)
and the recording is named "<split>/<id>".
Read a file back with `rerun.chunk.RrdReader(path).stream().to_chunks()`.
"""
from __future__ import annotations

import os
import re
import uuid
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from rerun.error_utils import catch_and_log_exceptions

from dbfly.geometry import body_to_world, yaw_to_quat
from dbfly.evaluation.records import RECORD_POLICIES, should_record  # noqa: F401 (the selector of eval.rerun)
from dbfly.sim.world import GROUND_CELL, KIND_OBSTACLE, World

APPLICATION_ID = "dbfly"
STEP_TIMELINE = "step"

_FLOWN_COLOUR, _EXPERT_COLOUR = (30, 144, 255), (255, 140, 0)
_TARGET_COLOUR, _UAV_COLOUR = (255, 0, 255), (250, 250, 250)
_WAYPOINT_COLOUR, _BAD_WAYPOINT_COLOUR = (255, 230, 0), (230, 40, 40)
_IDENTITY = np.array([0.0, 0.0, 0.0, 1.0])
_DECISION_FIELDS = ("target_direction", "corridor_state", "diagnosis", "action", "stop")


# ------------------------------------------------------------------------ helpers
def _get(d: Any, key: str, default: Any = None) -> Any:
    """Field of a decision/record given as a dict or as an object (e.g. a Decision)."""
    if isinstance(d, dict):
        return d.get(key, default)
    return getattr(d, key, default)


def _fmt(v: Any) -> str:
    if v is None:
        return "-"
    if isinstance(v, bool):
        return "yes" if v else "no"
    if isinstance(v, (float, np.floating)):
        return f"{float(v):.2f}"
    return str(v)


def _scalar(v: Any) -> Any:
    """Plain Python value for properties (numpy scalars -> Python, None kept)."""
    if isinstance(v, np.generic):
        return v.item()
    return v


def _points(x: Any) -> np.ndarray:
    a = np.asarray(x if x is not None else np.zeros((0, 3)), float)
    return a.reshape(-1, 3)


def _target_object_id(world: World, target: np.ndarray | None, record: dict) -> int | None:
    """The object standing at the record's target: `record["target_object_id"]` if given,
    else the object whose centre is nearest to the target, if within its own size."""
    if record.get("target_object_id") is not None:
        return int(record["target_object_id"])
    ids = world.object_ids()
    if target is None or not ids:
        return None
    centres = np.stack([world.object_center(i) for i in ids])
    d = np.linalg.norm(centres - target, axis=1)
    k = int(np.argmin(d))
    lo, hi = world.object_bounds(ids[k])
    return ids[k] if d[k] <= max(1.0, float(np.linalg.norm(hi - lo))) else None


# ------------------------------------------------------------------------ static world
_GROUND_TEXELS = 384  # at most this many texels along a side of the ground texture


def _log_ground(rec: rr.RecordingStream, world: World) -> None:
    """The ground as one textured quad at z = 0: the region colours sampled on a grid
    (paint order kept by `World.ground_region`), texel row i = north, column j = east."""
    e = float(world.extent)
    n = int(min(_GROUND_TEXELS, np.ceil(2 * e / GROUND_CELL)))
    c = -e + (np.arange(n) + 0.5) * (2 * e / n)
    xy = np.stack(np.meshgrid(c, c, indexing="ij"), -1)
    palette = np.concatenate([world.background_colour.reshape(1, 3), world.region_colour.reshape(-1, 3)])
    texture = palette.astype(np.uint8)[world.ground_region(xy)]
    rec.log("world/ground", rr.Mesh3D(vertex_positions=[[-e, -e, 0.0], [e, -e, 0.0], [e, e, 0.0], [-e, e, 0.0]],
                                      triangle_indices=[[0, 1, 2], [0, 2, 3]],
                                      vertex_texcoords=[[0.0, 0.0], [0.0, 1.0], [1.0, 1.0], [1.0, 0.0]],
                                      albedo_texture=texture,
                                      face_rendering=rr.components.MeshFaceRendering.DoubleSided), static=True)


def _log_world(rec: rr.RecordingStream, world: World, target: np.ndarray | None, record: dict) -> str | None:
    """Ground, obstacles and objects (static); returns the target object's name if found."""
    solid = rr.components.FillMode.Solid
    _log_ground(rec, world)
    categories = sorted(set(world.box_category))
    class_of = {c: i + 1 for i, c in enumerate(categories)}
    rec.log("world", rr.AnnotationContext([(class_of[c], c) for c in categories]), static=True)
    tid = _target_object_id(world, target, record)
    is_target = world.box_id == tid if tid is not None else np.zeros(world.num_boxes, bool)
    obstacle = world.box_kind == KIND_OBSTACLE
    groups = (("world/obstacles", obstacle), ("world/objects/distractors", ~obstacle & ~is_target),
              ("world/objects/target", is_target & ~obstacle))
    quats = yaw_to_quat(world.box_yaw).reshape(-1, 4)
    for path, sel in groups:
        idx = np.flatnonzero(sel)
        if not len(idx):
            continue
        labels = [world.box_category[i] if world.box_kind[i] == KIND_OBSTACLE
                  else f"{world.box_colour_name[i]} {world.box_category[i]}" for i in idx]
        rec.log(path, rr.Boxes3D(centers=world.box_center[idx], half_sizes=world.box_half[idx], quaternions=quats[idx],
                                 colors=world.box_colour[idx], labels=labels, show_labels=False, fill_mode=solid,
                                 class_ids=[class_of[world.box_category[i]] for i in idx]), static=True)
    # one visible name per distractor object (parts share the id)
    names, tops = [], []
    for oid in sorted({int(world.box_id[i]) for i in np.flatnonzero(~obstacle & ~is_target)}):
        info = world.object_info(oid)
        lo, hi = world.object_bounds(oid)
        names.append(f"{info['colour_name']} {info['category']}")
        tops.append([(lo[0] + hi[0]) / 2, (lo[1] + hi[1]) / 2, lo[2] - 0.3])
    if names:
        rec.log("world/objects/labels", rr.Points3D(tops, radii=0.1, labels=names, show_labels=True), static=True)
    if tid is None:
        return None
    lo, hi = world.object_bounds(tid)
    rec.log("world/target/bounds", rr.Boxes3D(mins=[lo - 0.3], sizes=[hi - lo + 0.6], colors=[_TARGET_COLOUR],
                                              radii=0.06), static=True)
    info = world.object_info(tid)
    return f"{info['colour_name']} {info['category']}"


# ------------------------------------------------------------------------ per step
def _decision_line(t: int, dec: Any) -> str:
    parts = [f"step {t}:"] + [f"{k}={_fmt(_get(dec, k))}" for k in _DECISION_FIELDS]
    parts.append(f"distance={_fmt(_get(dec, 'distance'))}")
    if not _get(dec, "parse_ok", True):
        parts.append(f"parse_failed({_fmt(_get(dec, 'reason'))})")
    return " ".join(parts)


def _decision_markdown(t: int, dec: Any) -> str:
    rows = [f"| {k} | {_fmt(_get(dec, k))} |" for k in _DECISION_FIELDS + ("distance", "parse_ok", "reason")]
    raw = _get(dec, "raw_text") or ""
    return "\n".join([f"## Step {t}", "", "| field | value |", "|---|---|", *rows, "", "raw answer:", "",
                      "```", str(raw).replace("```", "'''"), "```"])


def _log_step(rec: rr.RecordingStream, t: int, p: np.ndarray, q: np.ndarray, p_next: np.ndarray | None,
              dec: Any, frame: dict | None) -> None:
    rec.set_time(STEP_TIMELINE, sequence=t)
    rec.log("world/uav", rr.Transform3D(translation=p, quaternion=rr.Quaternion(xyzw=q)))
    if p_next is not None:
        rec.log("world/path/step", rr.LineStrips3D([np.stack([p, p_next])], colors=[_UAV_COLOUR], radii=0.1))
    for key in ("front", "down"):
        img = None if frame is None else _get(frame, key)
        if img is not None:
            img = np.asarray(img)
            if img.dtype != np.uint8:
                img = np.clip(img, 0, 255).astype(np.uint8)
            rec.log(f"images/{key}", rr.Image(img, color_model="RGB" if img.ndim == 3 and img.shape[-1] == 3 else None))
    if dec is None:
        return
    summary = " | ".join(_fmt(_get(dec, k)) for k in ("action", "target_direction", "corridor_state", "diagnosis"))
    label = f"t={t} {summary} stop={_fmt(_get(dec, 'stop'))}"
    rec.log("world/uav/label", rr.Points3D([[0.0, 0.0, 0.0]], radii=0.05, labels=[label], show_labels=True))
    w = _get(dec, "waypoints_body")
    w = None if w is None else np.asarray(w, float).reshape(-1, 3)
    if w is not None and len(w):
        wp = body_to_world(w, p, q)
        colour = _WAYPOINT_COLOUR if _get(dec, "parse_ok", True) else _BAD_WAYPOINT_COLOUR
        rec.log("world/waypoints/points", rr.Points3D(wp, radii=0.15, colors=[colour],
                                                      labels=[f"w{k + 1}" for k in range(len(wp))]))
        rec.log("world/waypoints/line", rr.LineStrips3D([np.vstack([p[None], wp])], colors=[colour], radii=0.05))
    else:
        rec.log("world/waypoints", rr.Clear(recursive=True))
    rec.log("decision", rr.TextDocument(_decision_markdown(t, dec), media_type=rr.MediaType.MARKDOWN))
    rec.log("log", rr.TextLog(_decision_line(t, dec), level=rr.TextLogLevel.INFO if _get(dec, "parse_ok", True)
                              else rr.TextLogLevel.WARN))
    dist = _get(dec, "distance")
    if dist is not None and np.isfinite(float(dist)):
        rec.log("plots/distance", rr.Scalars(float(dist)))


# ------------------------------------------------------------------------ blueprint
def default_blueprint() -> rrb.Blueprint:
    """3-D world on the left, the two camera images stacked on the right; the distance plot,
    the decision log and the decision/episode documents below."""
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(
                rrb.Spatial3DView(origin="world", name="world (NED)"),
                rrb.Vertical(rrb.Spatial2DView(origin="images/front", name="front"),
                             rrb.Spatial2DView(origin="images/down", name="down")),
                column_shares=[3, 2]),
            rrb.Horizontal(
                rrb.TimeSeriesView(origin="plots", name="distance to target"),
                rrb.TextLogView(origin="log", name="decisions"),
                rrb.Tabs(rrb.TextDocumentView(origin="decision", name="decision"),
                         rrb.TextDocumentView(origin="episode", name="episode")),
                column_shares=[1, 2, 1]),
            row_shares=[3, 1]),
        rrb.TimePanel(timeline=STEP_TIMELINE),
        collapse_panels=True,
    )


# ------------------------------------------------------------------------ episode
_OUTCOME_KEYS = ("success", "oracle_success", "final_distance", "path_length", "expert_path_length", "steps",
                 "end_reason", "parse_failures")


def _episode_markdown(record: dict, instruction: str) -> str:
    rows = [f"| {k} | {_fmt(record.get(k))} |" for k in _OUTCOME_KEYS]
    return "\n".join([f"# Episode {record.get('id', '?')} ({record.get('split', '?')})", "",
                      f"**Instruction:** {instruction or '-'}", "", "| outcome | value |", "|---|---|", *rows])


def _log_episode(rec: rr.RecordingStream, record: dict, world: World | None, frames: Sequence[dict] | None,
                 expert_positions: Any, instruction: str) -> None:
    rec.send_recording_name(f"{record.get('split', '')}/{record.get('id', '')}")
    props = {k: _scalar(record.get(k)) for k in ("id", "split") + _OUTCOME_KEYS}
    props["instruction"] = instruction
    rec.send_property("episode", rr.AnyValues(**props))
    rec.log("episode", rr.TextDocument(_episode_markdown(record, instruction), media_type=rr.MediaType.MARKDOWN),
            static=True)
    rec.log("world", rr.ViewCoordinates.FRD, static=True)  # NED: x north, y east, z down (right-handed)

    positions = _points(record.get("positions"))
    target = None if record.get("target") is None else np.asarray(record["target"], float).reshape(3)
    target_name = _log_world(rec, world, target, record) if world is not None else None
    if target is not None:
        label = f"target: {target_name}" if target_name else "target"
        rec.log("world/target", rr.Points3D([target], radii=0.5, colors=[_TARGET_COLOUR], labels=[label],
                                            show_labels=True), static=True)
    flown = _points(record.get("flown_positions")) if record.get("flown_positions") is not None else positions
    if len(flown) >= 2:
        rec.log("world/path/flown", rr.LineStrips3D([flown], colors=[_FLOWN_COLOUR], radii=0.08, labels=["flown"]),
                static=True)
    expert = _points(expert_positions)
    if len(expert) >= 2:
        rec.log("world/path/expert", rr.LineStrips3D([expert], colors=[_EXPERT_COLOUR], radii=0.08, labels=["expert"]),
                static=True)
    if len(positions):
        cols = np.tile(np.asarray(_FLOWN_COLOUR, np.uint8), (len(positions), 1))
        cols[0], cols[-1] = (40, 200, 60), (230, 40, 40)
        rec.log("world/path/poses", rr.Points3D(positions, radii=0.12, colors=cols,
                                                labels=[f"pose {i}" for i in range(len(positions))]), static=True)
    rec.log("world/uav/body", rr.Boxes3D(half_sizes=[[0.4, 0.4, 0.08]], colors=[_UAV_COLOUR]), static=True)
    rec.log("world/uav", rr.TransformAxes3D(1.0), static=True)
    rec.log("plots/distance", rr.SeriesLines(names=["distance to target after step"], colors=[_TARGET_COLOUR]),
            static=True)

    decisions = list(record.get("decisions") or [])
    orientations = record.get("orientations")
    quats = None if orientations is None else np.asarray(orientations, float).reshape(-1, 4)
    n_steps = len(decisions) if decisions else max(len(positions) - 1, 0)
    for t in range(n_steps):
        if not len(positions):
            break
        p = positions[min(t, len(positions) - 1)]
        q = quats[min(t, len(quats) - 1)] if quats is not None and len(quats) else _IDENTITY
        p_next = positions[t + 1] if t + 1 < len(positions) else None
        frame = frames[t] if frames is not None and t < len(frames) else None
        _log_step(rec, t, p, q, p_next, decisions[t] if t < len(decisions) else None, frame)


_SURROGATE = re.compile("[\ud800-\udfff]")


def _text(x: Any) -> Any:
    """Strings as Rerun can store them: a lone surrogate (e.g. "\\ud800" from a JSON escape) has no
    UTF-8 form and would abort the recording; it becomes U+FFFD. Containers are cleaned through."""
    if isinstance(x, str):
        return _SURROGATE.sub("\ufffd", x)
    if isinstance(x, dict):
        return {k: _text(v) for k, v in x.items()}
    if isinstance(x, (list, tuple)):
        return type(x)(_text(v) for v in x)
    return x


def record_episode(path: str | os.PathLike, record: dict, world: World | None = None,
                   frames: list[dict] | None = None, expert_positions: Any = None, instruction: str = "",
                   blueprint: bool = True, *, recording_id: str | None = None) -> Path:
    """Write one episode as a `.rrd` file at `path` (parents created) and return the path.

    record: the episode record (see the module docstring for what is logged); frames: the
    observation per step {"front", "down"} (H,W,3) uint8, aligned with record["decisions"];
    expert_positions: (T,3) expert trajectory; blueprint: send the default layout with the
    file. The orientation of a pose falls back to identity (heading north) when the record has
    no "orientations". recording_id defaults to a UUID derived from the absolute path, so two
    files never merge in the viewer and rewriting a file keeps its id.
    The file is complete and closed when this returns; on error no file is left behind."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    record, instruction = _text(record), _text(instruction)
    rid = recording_id or str(uuid.uuid5(uuid.NAMESPACE_URL, str(path.resolve())))
    tmp = path.with_name(f".{path.name}.{uuid.uuid4().hex[:8]}.part")
    rec = rr.RecordingStream(application_id=APPLICATION_ID, recording_id=rid, default_enabled=True)
    if not rec.is_enabled():
        raise RuntimeError("Rerun logging is disabled (environment variable RERUN=off); cannot record an episode")
    try:
        rec.set_log_time_enabled(False)  # only the "step" timeline: files are reproducible
        rec.set_log_tick_enabled(False)
        rec.save(tmp, default_blueprint=default_blueprint() if blueprint else None)
        with catch_and_log_exceptions(context="dbfly.record_episode", strict=True):  # raise, don't warn
            _log_episode(rec, record, world, frames, expert_positions, instruction)
        rec.flush()
        rec.disconnect()  # FileSink: writes the footer and closes the file
        os.replace(tmp, path)
    except BaseException:
        rec.disconnect()
        tmp.unlink(missing_ok=True)
        raise
    finally:
        del rec
    return path
