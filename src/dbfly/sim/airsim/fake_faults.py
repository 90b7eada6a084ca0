"""Faults armed in the fake AirSim / scene servers (``fake_inject``): which call fails, how, when."""
from __future__ import annotations

from typing import Sequence

FAULT_KINDS = ("delay", "drop", "malformed", "crash", "error", "stall", "slow")


class Faults:
    """Armed faults; each matches a method ('*' any) after skipping `after` matching calls."""

    def __init__(self, specs: Sequence[dict] = ()):
        self.specs = [self.check(dict(s)) for s in specs]

    @staticmethod
    def check(s: dict) -> dict:
        """A fault spec with its defaults filled in (a ValueError names an unknown kind)."""
        if s.get("fault") not in FAULT_KINDS:
            raise ValueError(f"fault must be one of {FAULT_KINDS}, got {s.get('fault')!r}")
        s.setdefault("method", "moveOnPath" if s["fault"] in ("stall", "slow") else "*")
        s.setdefault("count", 1)
        s.setdefault("after", 0)
        return s

    def add(self, spec: dict) -> None:
        self.specs.append(self.check(dict(spec)))

    def take(self, method: str, kinds: Sequence[str]) -> dict | None:
        for s in self.specs:
            if s["fault"] not in kinds or s["method"] not in ("*", method) or s["count"] == 0:
                continue
            if s["after"] > 0:
                s["after"] -= 1
                continue
            if s["count"] > 0:
                s["count"] -= 1
            return s
        return None
