"""The Decision a policy returns for one step (DESIGN.md core types); the words are dbfly.vocab's.

A Decision is what every policy (baselines, the VLM policy) hands to the closed loop:
the deliberation fields of the variant, five body-frame waypoints, the raw text it came
from and an account of every repair the parser had to make.

Conventions (decisions of this module):
- `stop` is a ``bool`` (True = "yes", False = "no") or ``None`` when the variant has no
  stop field or the answer's stop could not be read. The closed loop stops only on
  ``stop is True``; ``None`` never stops. The JSON answer keeps the paper's "yes"/"no".
- `target_direction`, `diagnosis`, `action` are one of the vocabularies below or ``None``
  (variant without the field, or the answer's value was missing/invalid).
- `waypoints_body` is a float64 array (K, 3), K = 5 by default; offsets from the current
  position in the current FRD body frame (PROTOCOL.md section 1).
- `fallbacks` lists every repair applied while parsing, in the order they were detected;
  `reason` is the first of them (None when nothing was repaired); `parse_ok` is True only
  when `fallbacks` is empty.
- Construction is keyword-only (``Decision(waypoints_body=..., action="forward")``).
"""
from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

from dbfly.vocab import FIELD_VALUES, N_WAYPOINTS, STOP_VALUES


def stop_to_str(stop: "bool | str | None") -> "str | None":
    """True/"yes" -> "yes", False/"no" -> "no", None -> None; anything else ValueError."""
    if stop is None:
        return None
    if isinstance(stop, (bool, np.bool_)):
        return "yes" if bool(stop) else "no"
    if isinstance(stop, str) and stop in STOP_VALUES:
        return stop
    raise ValueError(f"stop must be bool, 'yes', 'no' or None, got {stop!r}")


def stop_to_bool(stop: "bool | str | None") -> "bool | None":
    """Inverse of :func:`stop_to_str`."""
    s = stop_to_str(stop)
    return None if s is None else s == "yes"


@dataclass(eq=False, kw_only=True)
class Decision:
    waypoints_body: np.ndarray  # (K,3) float64, body frame offsets
    target_direction: str | None = None
    diagnosis: str | None = None
    action: str | None = None
    stop: bool | None = None
    raw_text: str = ""
    parse_ok: bool = True
    reason: str | None = None
    fallbacks: tuple[str, ...] = field(default=())

    def __post_init__(self):
        wp = np.array(self.waypoints_body, dtype=np.float64)
        if wp.ndim != 2 or wp.shape[1] != 3:
            raise ValueError(f"waypoints_body must have shape (K,3), got {wp.shape}")
        self.waypoints_body = wp
        for name, allowed in FIELD_VALUES.items():
            v = getattr(self, name)
            if v is not None and v not in allowed:
                raise ValueError(f"{name}={v!r} not in {allowed}")
        self.stop = stop_to_bool(self.stop)
        self.fallbacks = tuple(self.fallbacks)
        self.parse_ok = bool(self.parse_ok)

    @property
    def stop_str(self) -> str | None:
        """The stop flag as the answer writes it: "yes", "no" or None."""
        return stop_to_str(self.stop)

    @classmethod
    def fallback(cls, raw_text: str, reason: str, variant: Any = None,
                 n_waypoints: int = N_WAYPOINTS) -> "Decision":
        """The released fallback: stop "no" and all-zero waypoints (hover in place).

        Enum fields are None. With a `variant` (a Variant) lacking the stop field, stop is
        None instead of False.
        """
        stop = None if variant is not None and not variant.has("stop") else False
        return cls(
            waypoints_body=np.zeros((n_waypoints, 3)),
            stop=stop,
            raw_text=raw_text,
            parse_ok=False,
            reason=reason,
            fallbacks=(reason,),
        )

    def to_dict(self) -> dict[str, Any]:
        """JSON-ready record (stop as bool/None, waypoints as nested lists)."""
        return {
            "target_direction": self.target_direction,
            "diagnosis": self.diagnosis,
            "action": self.action,
            "stop": self.stop,
            "waypoints_body": self.waypoints_body.tolist(),
            "raw_text": self.raw_text,
            "parse_ok": self.parse_ok,
            "reason": self.reason,
            "fallbacks": list(self.fallbacks),
        }

    @classmethod
    def from_dict(cls, d: dict[str, Any]) -> "Decision":
        """Inverse of :meth:`to_dict`; stop may also be "yes"/"no"."""
        return cls(
            waypoints_body=np.asarray(d["waypoints_body"], dtype=np.float64).reshape(-1, 3),
            target_direction=d.get("target_direction"),
            diagnosis=d.get("diagnosis"),
            action=d.get("action"),
            stop=d.get("stop"),
            raw_text=d.get("raw_text", ""),
            parse_ok=d.get("parse_ok", True),
            reason=d.get("reason"),
            fallbacks=tuple(d.get("fallbacks", ())),
        )

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Decision):
            return NotImplemented
        return (
            self.target_direction == other.target_direction
            and self.diagnosis == other.diagnosis
            and self.action == other.action
            and self.stop == other.stop
            and self.raw_text == other.raw_text
            and self.parse_ok == other.parse_ok
            and self.reason == other.reason
            and self.fallbacks == other.fallbacks
            and self.waypoints_body.shape == other.waypoints_body.shape
            and bool(np.array_equal(self.waypoints_body, other.waypoints_body))
        )

    __hash__ = None  # mutable, holds an array

    def __repr__(self) -> str:
        wp = np.array2string(self.waypoints_body, precision=4, separator=", ")
        return (f"Decision(target_direction={self.target_direction!r}, diagnosis={self.diagnosis!r}, "
                f"action={self.action!r}, stop={self.stop!r}, parse_ok={self.parse_ok}, "
                f"reason={self.reason!r}, fallbacks={self.fallbacks!r}, waypoints_body={wp})")
