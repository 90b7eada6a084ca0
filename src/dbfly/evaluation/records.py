"""Episode records: one JSON line per finished episode, appended as it finishes, resumable."""
from __future__ import annotations

import json
import os
from pathlib import Path

import numpy as np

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

    def write(self, record: dict) -> None:
        if record["id"] in self.done:
            raise ValueError(f"episode {record['id']} already recorded in {self.path}")
        self._f.write(json.dumps(record, default=_jsonable) + "\n")
        self._f.flush()
        os.fsync(self._f.fileno())
        self.done.add(record["id"])

    def close(self) -> None:
        self._f.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
