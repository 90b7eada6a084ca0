"""The remote-policy wire protocol (msgpack over websockets), shared by the server (dbfly-serve),
the evaluator's client (policy=remote) and vehicle clients.

Every message is one binary websocket frame holding one msgpack map with a "type":
- client ``{"type": "hello", "protocol": 1}`` -> server ``{"type": "hello", ...metadata}``
  (protocol version, policy, variant and its fields, expected image size, model name and
  revision, decoding mode, limits);
- client ``{"type": "act", "id": ID, "items": [STEP, ...]}`` -> server ``{"type": "result",
  "id": ID, "decisions": [DECISION, ...], "timing": {...}}``;
- any refusal: ``{"type": "error", "id": ID or None, "code": CODE, "message": TEXT}``; code
  "busy" means the request was not queued (retry later), nothing else was done with it.

STEP = {"episode_id": str, "step": int, "instruction": str, "prior": direction,
        "corridor_state": corridor state or None, "front": IMAGE, "down": IMAGE,
        "pose": {"position": [x, y, z], "orientation_xyzw": [x, y, z, w]} (optional)}
IMAGE = {"enc": "raw", "shape": [H, W, 3], "data": bytes} (uint8 RGB, row-major) or
        {"enc": "png" | "jpeg", "data": bytes} (RGB). Never pickle, never msgpack ext types.
DECISION = Decision.to_dict() (waypoints as nested lists of float64).
"""
from __future__ import annotations

import io
import math
from dataclasses import dataclass
from typing import Any, Sequence

import numpy as np

from dbfly.decision import Decision
from dbfly.vocab import CORRIDOR_STATES, DIRECTIONS

PROTOCOL_VERSION = 1
IMAGE_ENCODINGS = ("raw", "png", "jpeg")
ITEM_KEYS = {"episode_id", "step", "instruction", "prior", "corridor_state", "front", "down", "pose"}
REQUIRED_ITEM_KEYS = ("episode_id", "step", "instruction", "prior", "front", "down")
MAX_INSTRUCTION_CHARS = 4000
MAX_ID_CHARS = 256


class WireError(ValueError):
    """A message that breaks the protocol: ``code`` goes back to the client with the message."""

    def __init__(self, code: str, message: str):
        super().__init__(f"{code}: {message}")
        self.code, self.message = code, message


@dataclass(frozen=True)
class Limits:
    """What one request may carry (the server's defaults; conf/serve_app.yaml)."""

    max_items: int = 64
    max_image_side: int = 2048
    max_image_pixels: int = 2048 * 2048


def pack(obj: Any) -> bytes:
    return __import__("msgpack").packb(obj, use_bin_type=True)


def unpack(data: bytes, max_bytes: int) -> dict:
    """One msgpack map, nothing after it; ext types (and so pickled objects or timestamps) refused."""
    import msgpack

    if not isinstance(data, (bytes, bytearray, memoryview)):
        raise WireError("bad_message", "text frames are not accepted: send one msgpack map as a binary frame")
    if len(data) > max_bytes:
        raise WireError("too_large", f"{len(data)} bytes (limit {max_bytes})")
    try:
        obj = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True, max_ext_len=0, max_map_len=64,
                              max_array_len=4096)
    except Exception as e:  # noqa: BLE001 - msgpack raises several types (ExtraData, ValueError, FormatError...)
        raise WireError("bad_msgpack", f"not a single valid msgpack value ({type(e).__name__}: {e})") from None
    if not isinstance(obj, dict) or not isinstance(obj.get("type"), str):
        raise WireError("bad_request", "a message is a msgpack map with a string 'type'")
    return obj


def error(code: str, message: str, request_id: Any = None, **extra) -> dict:
    return {"type": "error", "id": request_id, "code": code, "message": message, **extra}


# ----------------------------------------------------------------------------- images


def encode_image(image: np.ndarray, encoding: str = "raw", jpeg_quality: int = 95) -> dict:
    a = np.ascontiguousarray(image)
    if a.ndim != 3 or a.shape[2] != 3 or a.dtype != np.uint8:
        raise ValueError(f"expected an RGB uint8 array (H, W, 3), got {a.dtype} {a.shape}")
    if encoding == "raw":
        return {"enc": "raw", "shape": list(a.shape), "data": a.tobytes()}
    if encoding not in ("png", "jpeg"):
        raise ValueError(f"image encoding must be one of {IMAGE_ENCODINGS}, got {encoding!r}")
    from PIL import Image

    buf = io.BytesIO()
    kw = {"compress_level": 1} if encoding == "png" else {"quality": int(jpeg_quality)}
    Image.fromarray(a).save(buf, format=encoding.upper(), **kw)
    return {"enc": encoding, "data": buf.getvalue()}


def _check_size(where: str, h: int, w: int, limits: Limits) -> None:
    if not (1 <= h <= limits.max_image_side and 1 <= w <= limits.max_image_side) or h * w > limits.max_image_pixels:
        raise WireError("image_too_large", f"{where}: {w}x{h} px is outside the limits (side <= {limits.max_image_side}, "
                                           f"<= {limits.max_image_pixels} pixels)")


def decode_image(obj: Any, where: str, limits: Limits) -> np.ndarray:
    """An IMAGE map -> (H, W, 3) uint8; the size is checked before any pixel is decoded."""
    if not isinstance(obj, dict):
        raise WireError("bad_request", f"{where}: expected an image map {{'enc', 'data'[, 'shape']}}")
    enc, data = obj.get("enc"), obj.get("data")
    if enc not in IMAGE_ENCODINGS:
        raise WireError("bad_request", f"{where}.enc: expected one of {list(IMAGE_ENCODINGS)}, got {enc!r}")
    if not isinstance(data, bytes):
        raise WireError("bad_request", f"{where}.data: expected bytes (msgpack bin), got {type(data).__name__}")
    extra = set(obj) - ({"enc", "data", "shape"} if enc == "raw" else {"enc", "data"})
    if extra:
        raise WireError("bad_request", f"{where}: unknown keys {sorted(extra)}")
    if enc == "raw":
        shape = obj.get("shape")
        if not (isinstance(shape, list) and len(shape) == 3 and all(type(s) is int for s in shape) and shape[2] == 3):
            raise WireError("bad_request", f"{where}.shape: expected [H, W, 3] integers, got {shape!r}")
        _check_size(where, shape[0], shape[1], limits)
        if len(data) != shape[0] * shape[1] * 3:
            raise WireError("bad_request", f"{where}.data: {len(data)} bytes for shape {shape} (needs {shape[0] * shape[1] * 3})")
        return np.frombuffer(data, dtype=np.uint8).reshape(shape).copy()
    return _decode_compressed(data, enc, where, limits)


def _decode_compressed(data: bytes, enc: str, where: str, limits: Limits) -> np.ndarray:
    from PIL import Image

    try:
        im = Image.open(io.BytesIO(data), formats=[enc.upper()])
        w, h = im.size
        _check_size(where, h, w, limits)  # before decoding: a decompression bomb never allocates
        if im.mode != "RGB":
            raise WireError("bad_request", f"{where}: expected an RGB {enc.upper()}, got mode {im.mode}")
        im.load()
    except WireError:
        raise
    except Image.DecompressionBombError as e:  # PIL's own guard, above ours
        raise WireError("image_too_large", f"{where}: {e}") from None
    except Exception as e:  # noqa: BLE001 - PIL raises many types on broken or truncated files
        raise WireError("bad_image", f"{where}: not a decodable {enc.upper()} ({type(e).__name__}: {e})") from None
    return np.asarray(im, dtype=np.uint8).copy()


# ----------------------------------------------------------------------------- steps


def encode_item(episode_id: str, step: int, instruction: str, prior: str, corridor_state: "str | None",
                front: np.ndarray, down: np.ndarray, pose=None, encoding: str = "raw") -> dict:
    """One STEP map (pose: anything with position and orientation_xyzw, or None)."""
    item = {"episode_id": str(episode_id), "step": int(step), "instruction": instruction, "prior": prior,
            "corridor_state": corridor_state, "front": encode_image(front, encoding), "down": encode_image(down, encoding)}
    if pose is not None:
        item["pose"] = {"position": [float(x) for x in np.asarray(pose.position).ravel()],
                        "orientation_xyzw": [float(x) for x in np.asarray(pose.orientation_xyzw).ravel()]}
    return item


def _floats(v: Any, n: int, where: str) -> list[float]:
    if not (isinstance(v, list) and len(v) == n and all(type(x) in (int, float) and math.isfinite(x) for x in v)):
        raise WireError("bad_request", f"{where}: expected {n} finite numbers, got {v!r}"[:300])
    return [float(x) for x in v]


def _check_item_fields(item: Any, where: str) -> None:
    """The STEP schema without the images (cheap: run on the event loop before any decoding)."""
    if not isinstance(item, dict):
        raise WireError("bad_request", f"{where}: expected a map")
    missing = [k for k in REQUIRED_ITEM_KEYS if k not in item]
    if missing:
        raise WireError("bad_request", f"{where}: missing keys {missing}")
    extra = set(item) - ITEM_KEYS
    if extra:
        raise WireError("bad_request", f"{where}: unknown keys {sorted(extra)}")
    eid, step, instr = item["episode_id"], item["step"], item["instruction"]
    if not isinstance(eid, str) or not 0 < len(eid) <= MAX_ID_CHARS:
        raise WireError("bad_request", f"{where}.episode_id: expected a string of 1..{MAX_ID_CHARS} characters")
    if type(step) is not int or step < 0:
        raise WireError("bad_request", f"{where}.step: expected an integer >= 0, got {step!r}")
    if not isinstance(instr, str) or len(instr) > MAX_INSTRUCTION_CHARS:
        raise WireError("bad_request", f"{where}.instruction: expected a string of <= {MAX_INSTRUCTION_CHARS} characters")
    if item["prior"] not in DIRECTIONS:
        raise WireError("bad_request", f"{where}.prior: expected one of {list(DIRECTIONS)}, got {item['prior']!r}")
    c = item.get("corridor_state")
    if c is not None and c not in CORRIDOR_STATES:
        raise WireError("bad_request", f"{where}.corridor_state: expected one of {list(CORRIDOR_STATES)} or nil, got {c!r}")
    pose = item.get("pose")
    if pose is not None:
        if not isinstance(pose, dict) or set(pose) != {"position", "orientation_xyzw"}:
            raise WireError("bad_request", f"{where}.pose: expected {{'position', 'orientation_xyzw'}}")
        _floats(pose["position"], 3, f"{where}.pose.position")
        _floats(pose["orientation_xyzw"], 4, f"{where}.pose.orientation_xyzw")


def check_act(msg: dict, limits: Limits) -> list[dict]:
    """The act request's schema (images excepted): its items, or WireError naming the first fault."""
    extra = set(msg) - {"type", "id", "items"}
    if extra:
        raise WireError("bad_request", f"unknown keys {sorted(extra)}")
    rid = msg.get("id")
    if not (type(rid) is int or (isinstance(rid, str) and len(rid) <= MAX_ID_CHARS)):
        raise WireError("bad_request", "id: expected an integer or a short string")
    items = msg.get("items")
    if not isinstance(items, list) or not 1 <= len(items) <= limits.max_items:
        raise WireError("bad_request", f"items: expected a list of 1..{limits.max_items} step maps")
    for i, it in enumerate(items):
        _check_item_fields(it, f"items[{i}]")
    return items


@dataclass
class WireStep:
    """A decoded STEP: what a server-side policy needs to build its StepInput."""

    episode_id: str
    step: int
    instruction: str
    prior: str
    corridor_state: "str | None"
    front: np.ndarray
    down: np.ndarray
    position: "list[float] | None" = None
    orientation_xyzw: "list[float] | None" = None


def step_from(item: dict, front: np.ndarray, down: np.ndarray) -> WireStep:
    """A checked STEP map and its decoded views -> WireStep."""
    pose = item.get("pose") or {}
    return WireStep(item["episode_id"], item["step"], item["instruction"], item["prior"], item.get("corridor_state"),
                    front, down, pose.get("position"), pose.get("orientation_xyzw"))


def decisions_from_wire(objs: Any, n: int) -> list[Decision]:
    """A result's decisions -> Decision objects; a malformed reply is a WireError (a policy fault)."""
    if not isinstance(objs, list) or len(objs) != n:
        raise WireError("bad_reply", f"expected {n} decisions, got {type(objs).__name__} of {len(objs) if isinstance(objs, list) else '?'}")
    try:
        return [Decision.from_dict(d) for d in objs]
    except Exception as e:  # noqa: BLE001 - any malformed field
        raise WireError("bad_reply", f"malformed decision ({type(e).__name__}: {e})") from None


def variant_summary(variant) -> "dict | None":
    """What the handshake says of a Variant (None for a policy without one)."""
    if variant is None:
        return None
    return {"name": variant.name, "fields": list(variant.fields), "corridor": bool(variant.corridor),
            "stop_label": variant.stop_label, "stop_policy": variant.stop_policy}


def steps_of(batch: Sequence, encoding: str = "raw") -> list[dict]:
    """StepInputs -> STEP maps (the evaluator's side)."""
    return [encode_item(it.episode.id, it.step, it.episode.instruction, it.episode.prior, it.corridor_state,
                        it.observation.front, it.observation.down, it.observation.pose, encoding) for it in batch]
