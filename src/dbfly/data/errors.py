"""Bad-input handling for the dataset reader: exceptions and the load report.

Every rejected episode is an error that names its file and its problem; with
``skip_invalid`` the reader counts it here by reason instead (DESIGN.md: every
skipped item is counted and shown), and never replaces it by a default.
"""
from __future__ import annotations

from collections import Counter
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

# Why an episode was skipped. One reason per DatasetError.reason.
SKIP_REASONS = (
    "missing_file",  # mark.json, or both merged_data.json and log/ absent
    "bad_json",  # truncated or undecodable JSON
    "bad_format",  # valid JSON with missing keys or wrong shapes
    "non_finite_pose",  # NaN/inf in a trajectory position or orientation
    "zero_quaternion",  # an orientation of zero norm
    "too_few_frames",  # fewer than 2 frames: no sample can be labelled
    "non_finite_target",  # NaN/inf in mark.json's target position
    "unknown_cue",  # "It's ..." that is none of the four cues
    "missing_instruction",  # no (or an empty) instruction for the trajectory id
    "duplicate_id",  # the id is in more than one scene of the split: every copy (none can be told right)
    "target_too_far",  # mark.json's target farther than data.max_target_match_m from every spawn record
    "invalid_spawn_record",  # the nearest spawn record was rejected (SPAWN_RECORD_REASONS): target unknown
    "bad_image",  # a frame PNG that is truncated or does not decode
)
# Why a spawn-area record was rejected (counted per record, apart from the episodes).
SPAWN_RECORD_REASONS = (
    "bad_format",  # a field that is not a JSON number (strings, bools) or an asset that is not a string
    "non_finite_spawn_record",  # NaN/inf in a numeric field: argmin over NaN would retarget the whole scene
)
# Counted but not fatal.
WARNING_KINDS = (
    "no_cue",  # instruction without a direction cue: prior front
    "target_fallback",  # scene without spawn-area records: mark.json's target used
    "trajectory_length_mismatch",  # merged_data.json and log/ disagree on the frame count
)


class DatasetError(ValueError):
    """A corrupt or missing dataset entry; ``path`` names the offending file when known."""

    def __init__(self, problem: str, path: str | Path | None = None, reason: str = "bad_format"):
        self.problem = problem
        self.path = None if path is None else str(path)
        self.reason = reason
        super().__init__(f"{self.path}: {problem}" if self.path else problem)

    def __reduce__(self):  # keep path/reason across processes (multiprocessing loaders)
        return (type(self), (self.problem, self.path, self.reason))


class UnknownCueError(DatasetError):
    """The instruction carries "It's ..." but not one of the four known cues."""

    def __init__(self, problem: str, path: str | Path | None = None, reason: str = "unknown_cue"):
        super().__init__(problem, path, reason)


@dataclass
class LoadReport:
    """What a load did: episodes kept, skipped by reason, warnings by kind."""

    splits: list[str] = field(default_factory=list)
    loaded: int = 0
    skipped: Counter = field(default_factory=Counter)
    warnings: Counter = field(default_factory=Counter)
    spawn_records_skipped: dict[str, int] = field(default_factory=dict)  # per scene, < 18 fields
    # "Scene[i]" -> reason: keyed so that loads of several splits sharing a report count a record once
    spawn_records_rejected: dict[str, str] = field(default_factory=dict)
    messages: list[str] = field(default_factory=list)  # one line per skipped episode or rejected record

    @property
    def total_skipped(self) -> int:
        return int(sum(self.skipped.values()))

    def skip(self, err: DatasetError) -> None:
        self.skipped[err.reason] += 1
        self.messages.append(str(err))

    def reject_spawn_record(self, where: str, err: DatasetError) -> None:
        if where not in self.spawn_records_rejected:
            self.spawn_records_rejected[where] = err.reason
            self.messages.append(str(err))

    @property
    def spawn_records_invalid(self) -> Counter:
        """Rejected spawn-area records by reason."""
        return Counter(self.spawn_records_rejected.values())

    def warn(self, kind: str, n: int = 1) -> None:
        if kind not in WARNING_KINDS:
            raise ValueError(f"unknown warning kind {kind!r}; known: {WARNING_KINDS}")
        self.warnings[kind] += n

    def as_dict(self) -> dict[str, Any]:
        # Every reason and kind is present (zeros included) so metric tables have fixed columns.
        return {
            "splits": list(self.splits),
            "loaded": self.loaded,
            "skipped_total": self.total_skipped,
            "skipped": {r: int(self.skipped.get(r, 0)) for r in _ordered(SKIP_REASONS, self.skipped)},
            "warnings": {k: int(self.warnings.get(k, 0)) for k in _ordered(WARNING_KINDS, self.warnings)},
            "spawn_records_skipped": dict(self.spawn_records_skipped),
            "spawn_records_invalid": {r: int(self.spawn_records_invalid.get(r, 0))
                                      for r in _ordered(SPAWN_RECORD_REASONS, self.spawn_records_invalid)},
            "messages": list(self.messages),
        }

    def summary(self) -> str:
        lines = [f"loaded {self.loaded} episode(s) from split(s) {', '.join(self.splits) or '-'}; "
                 f"skipped {self.total_skipped}"]
        lines += [f"  skipped {reason}: {n}" for reason, n in sorted(self.skipped.items()) if n]
        lines += [f"  warning {kind}: {n}" for kind, n in sorted(self.warnings.items()) if n]
        n_spawn = sum(self.spawn_records_skipped.values())
        if n_spawn:
            per = ", ".join(f"{s}={n}" for s, n in sorted(self.spawn_records_skipped.items()) if n)
            lines.append(f"  spawn-area records with < 18 fields ignored: {n_spawn} ({per})")
        if self.spawn_records_rejected:
            per = ", ".join(f"{r}={n}" for r, n in sorted(self.spawn_records_invalid.items()))
            lines.append(f"  spawn-area records rejected: {len(self.spawn_records_rejected)} ({per})")
        lines += [f"  - {m}" for m in self.messages[:20]]
        if len(self.messages) > 20:
            lines.append(f"  ... and {len(self.messages) - 20} more")
        return "\n".join(lines)


def _ordered(known: tuple[str, ...], counts: Counter) -> list[str]:
    return list(known) + sorted(k for k in counts if k not in known)
