"""Episode records: the typed EpisodeResult, one JSON line per finished episode, appended as it
finishes, resumable."""
from __future__ import annotations

import json
import os
from collections.abc import Mapping
from dataclasses import dataclass, field, fields
from pathlib import Path
from typing import Any, Iterator

import numpy as np


@dataclass(frozen=True, eq=False)
class EpisodeResult(Mapping):
    """One finished episode (DESIGN.md core types), written once; metrics, MLflow tables, Rerun
    recordings and reports read these. The fields are the record's JSON keys, in its order; it
    also reads as a mapping (``r["success"]`` is ``r.success``), as a JSON line reads."""

    id: str
    split: str
    scene: str | None = None
    index: int | None = None  # position of the episode in its split (the recording selector's)
    instruction: str | None = None
    prior: str | None = None  # D0
    success: bool | None = None  # stopped, without collision, within the success radius
    oracle_success: bool | None = None  # a logged pose within the radius
    oracle_success_dense: bool | None = None  # any executed position within the radius
    final_distance: float | None = None  # m
    min_distance: float | None = None
    expert_path_length: float | None = None
    path_length: float | None = None
    steps: int | None = None  # decisions taken
    end_reason: str | None = None  # one of vocab.END_REASONS
    error: str | None = None
    parse_failures: int | None = None
    fallbacks: dict = field(default_factory=dict)  # parser repairs by kind
    policy_faults: dict = field(default_factory=dict)
    collision: bool | None = None
    sim_restarts: int | None = None
    sim_preemptions: int | None = None
    sim_faults: dict = field(default_factory=dict)
    sim_events: dict = field(default_factory=dict)
    positions: Any = None  # (T,3) logged positions, the start's first
    orientations: Any = None  # (T,4) xyzw
    target: Any = None  # (3,)
    decisions: list = field(default_factory=list)  # per step: the Decision's fields, t, corridor state, distance
    extras: dict = field(default_factory=dict)  # keys of a record line beyond these (kept, written last)

    def to_record(self) -> dict:
        """The JSON object of the record line."""
        out = {f.name: getattr(self, f.name) for f in fields(self) if f.name != "extras"}
        out.update(self.extras)
        return out

    @classmethod
    def from_record(cls, d: Mapping) -> "EpisodeResult":
        """A record line's object (fields it lacks are None or empty)."""
        if isinstance(d, EpisodeResult):
            return d
        names = _FIELD_NAMES
        kw = {k: v for k, v in d.items() if k in names}
        return cls(**kw, extras={k: v for k, v in d.items() if k not in names})

    # the mapping view
    def __getitem__(self, key: str):
        if key in _FIELD_NAMES:
            return getattr(self, key)
        return self.extras[key]

    def __iter__(self) -> Iterator[str]:
        yield from _FIELD_NAMES
        yield from self.extras

    def __len__(self) -> int:
        return len(_FIELD_NAMES) + len(self.extras)

    def __eq__(self, other) -> bool:
        if not isinstance(other, EpisodeResult):
            return NotImplemented
        return json.dumps(self.to_record(), default=_jsonable) == json.dumps(other.to_record(), default=_jsonable)

    __hash__ = None


_FIELD_NAMES = tuple(f.name for f in fields(EpisodeResult) if f.name != "extras")

RECORD_POLICIES = ("all", "failures", "none", "first:N")  # eval.rerun: which episodes get a recording


def should_record(policy: str, index: int, success: bool) -> bool:
    """Whether episode number `index` (0-based, in evaluation order) gets a recording.

    policy: "all", "failures" (episodes that did not succeed), "none", or "first:N" (the
    first N episodes, N >= 0). Anything else raises ValueError naming it."""
    p = str(policy).strip().lower() if policy is not None else ""
    if p == "all":
        return True
    if p == "none":
        return False
    if p == "failures":
        return not bool(success)
    if p.startswith("first:"):
        try:
            n = int(p[len("first:"):])
        except ValueError:
            n = -1
        if n >= 0:
            return int(index) < n
    raise ValueError(f"unknown rerun record policy {policy!r}; expected one of {RECORD_POLICIES} (N an integer >= 0)")


def records_path(run_dir: str | Path, split: str, num_shards: int = 1, shard_index: int = 0) -> Path:
    name = f"{split}.jsonl" if num_shards == 1 else f"{split}.shard{shard_index}of{num_shards}.jsonl"
    return Path(run_dir) / "records" / name


def _jsonable(x):
    if isinstance(x, np.ndarray):
        return np.round(x, 6).tolist()
    if isinstance(x, (np.floating,)):
        return float(x)
    if isinstance(x, (np.integer,)):
        return int(x)
    if isinstance(x, (np.bool_,)):
        return bool(x)
    raise TypeError(f"not JSON serialisable: {type(x).__name__}")


class RecordWriter:
    """Appends records to a JSONL file; on open it cuts a partial last line left by a killed
    run (counted in ``repaired_tail``) so that appending never merges two records."""

    def __init__(self, path: str | Path):
        self.path = Path(path)
        self.path.parent.mkdir(parents=True, exist_ok=True)
        self.repaired_tail = 0
        self.done: set[str] = set()
        if self.path.exists():
            data = self.path.read_bytes()
            cut = data.rfind(b"\n") + 1
            if cut < len(data):
                with open(self.path, "r+b") as f:
                    f.truncate(cut)
                self.repaired_tail = 1
            for i, raw in enumerate(data[:cut].split(b"\n"), 1):
                if raw.strip():
                    try:
                        self.done.add(json.loads(raw.decode("utf-8"))["id"])
                    except (UnicodeDecodeError, json.JSONDecodeError, KeyError, TypeError) as e:
                        raise ValueError(f"{self.path}:{i}: malformed record ({type(e).__name__}: {e})") from None
        self._f = open(self.path, "a", encoding="utf-8")

    def write(self, record: "EpisodeResult | dict") -> None:
        if record["id"] in self.done:
            raise ValueError(f"episode {record['id']} already recorded in {self.path}")
        line = record.to_record() if isinstance(record, EpisodeResult) else record
        self._f.write(json.dumps(line, default=_jsonable) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())
        self.done.add(record["id"])

    def close(self) -> None:
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
