"""What keeps a run directory whole: one evaluator per records file at a time, and no resume
under settings other than those that wrote the records (the run's fingerprint)."""
from __future__ import annotations

import fcntl
import hashlib
import json
import os
import socket
from pathlib import Path

FINGERPRINT = "fingerprint.json"  # in <run dir>/records/
WHOLE_HASH_MAX = 256 << 20  # bytes: files up to this are hashed whole
EDGE_BYTES = 8 << 20
RESUME_MODES = ("strict", "force")  # eval.resume: refuse a different fingerprint | resume anyway, noted in metrics


class RunDirBusy(RuntimeError):
    """Another process holds the run directory's lock."""


class FingerprintMismatch(ValueError):
    """The records were written under other result-deciding settings."""


def lock_name(num_shards: int, shard_index: int) -> str:
    # one lock per records-file family: the shards of one run may fly side by side
    return ".lock" if num_shards == 1 else f".lock.shard{shard_index}of{num_shards}"


class RunLock:
    """An exclusive, non-blocking flock held for the whole evaluation; the holder's pid is written
    into the lock file so that a second process can name it. The kernel drops the lock when the
    holder dies, so a stale file never blocks."""

    def __init__(self, run_dir: str | Path, name: str = ".lock", blocking: bool = False):
        self.path = Path(run_dir) / "records" / name
        self.blocking = blocking
        self._f = None

    def __enter__(self) -> "RunLock":
        self.path.parent.mkdir(parents=True, exist_ok=True)
        f = open(self.path, "a+", encoding="utf-8")
        try:
            fcntl.flock(f.fileno(), fcntl.LOCK_EX | (0 if self.blocking else fcntl.LOCK_NB))
        except BlockingIOError:
            f.seek(0)
            holder = f.read().strip() or "unknown pid"
            f.close()
            raise RunDirBusy(f"{self.path.parent.parent} is being evaluated by another process ({holder}; lock "
                             f"{self.path}): wait for it to end, or give another hydra.run.dir") from None
        f.seek(0)
        f.truncate()
        f.write(f"pid {os.getpid()} on {socket.gethostname()}\n")
        f.flush()
        self._f = f
        return self

    def __exit__(self, *exc) -> None:
        if self._f is not None:
            fcntl.flock(self._f.fileno(), fcntl.LOCK_UN)
            self._f.close()
            self._f = None


def weights_identity(path: str | Path) -> dict:
    """A content hash of a model or adapter directory (config and weight files), so that a
    retrained model under the same path is a different model."""
    root = Path(path)
    h = hashlib.sha256()
    files = sorted(p for p in root.rglob("*") if p.is_file() and p.suffix in (".json", ".safetensors", ".bin", ".model"))
    for p in files:
        size = p.stat().st_size
        h.update(f"{p.relative_to(root)}:{size}".encode())
        with open(p, "rb") as f:
            if size <= WHOLE_HASH_MAX:
                for block in iter(lambda: f.read(1 << 20), b""):
                    h.update(block)
            else:  # a multi-GB shard: its size and both ends (a full read would cost minutes per evaluation)
                h.update(f.read(EDGE_BYTES))
                f.seek(size - EDGE_BYTES)
                h.update(f.read(EDGE_BYTES))
    return {"path": str(root.resolve()), "sha256": h.hexdigest(), "files": len(files)}


def _flat(d, prefix: str = "") -> dict:
    if not isinstance(d, dict):
        return {prefix: d}
    out = {}
    for k, v in d.items():
        out.update(_flat(v, f"{prefix}.{k}" if prefix else str(k)))
    return out


def fingerprint_diff(old: dict, new: dict) -> list[str]:
    """'key: old -> new' for every leaf that differs (keys missing on one side included)."""
    a, b = _flat(old), _flat(new)
    return [f"{k}: {a.get(k, '<absent>')!r} -> {b.get(k, '<absent>')!r}" for k in sorted(set(a) | set(b))
            if a.get(k, "<absent>") != b.get(k, "<absent>")]


def _has_records(rec_dir: Path) -> bool:
    return any(p.stat().st_size > 0 for p in rec_dir.glob("*.jsonl"))


def check_fingerprint(run_dir: str | Path, fingerprint: dict, resume: str = "strict") -> list[str]:
    """Store the fingerprint with the records, or compare it with the stored one before a resume.

    Returns the differences accepted under ``resume=force`` (empty when none); raises
    FingerprintMismatch under ``strict``. Records without a stored fingerprint (written before
    fingerprints existed) count as a difference too: nobody can say what wrote them."""
    if resume not in RESUME_MODES:
        raise ValueError(f"eval.resume={resume!r}: must be one of {RESUME_MODES}")
    rec_dir = Path(run_dir) / "records"
    rec_dir.mkdir(parents=True, exist_ok=True)
    path = rec_dir / FINGERPRINT
    new = json.loads(json.dumps(fingerprint, default=str))  # as stored: tuples become lists
    with RunLock(run_dir, ".fingerprint.lock", blocking=True):  # shards check and write one at a time
        diffs: list[str] = []
        if _has_records(rec_dir):
            if path.exists():
                try:
                    old = json.loads(path.read_text(encoding="utf-8"))
                except (UnicodeDecodeError, json.JSONDecodeError) as e:
                    raise FingerprintMismatch(f"{path}: unreadable fingerprint ({e})") from None
                diffs = fingerprint_diff(old.get("fingerprint", {}), new)
            else:
                diffs = [f"<records in {rec_dir} have no {FINGERPRINT}>"]
        if diffs and resume == "strict":
            raise FingerprintMismatch(
                f"{run_dir}: its records were written under other settings; resuming would mix them. Differences: "
                + "; ".join(diffs[:10]) + (f" (+{len(diffs) - 10} more)" if len(diffs) > 10 else "")
                + ". Give another hydra.run.dir, or eval.resume=force to resume anyway (noted in metrics.json)")
        stored = {"fingerprint": new}
        if diffs:
            prev = json.loads(path.read_text(encoding="utf-8")) if path.exists() else {}
            stored["forced_resumes"] = prev.get("forced_resumes", []) + [diffs]
        elif path.exists():
            stored["forced_resumes"] = json.loads(path.read_text(encoding="utf-8")).get("forced_resumes", [])
        tmp = path.with_suffix(".tmp")
        tmp.write_text(json.dumps(stored, indent=1, sort_keys=True), encoding="utf-8")
        tmp.replace(path)
    return diffs
