"""Supervision statistics per split (`dbfly-data stats`)."""
from __future__ import annotations

from typing import Callable, Sequence

import numpy as np

from ..deliberation import label_episodes
from .samples import exclusion_counts, label_counts
from .sampling import select_samples


def split_stats(episodes: Sequence, variant, preset="paper", overrides=None, seed: int = 42,
                visibility: Callable | None = None) -> dict:
    """Samples, class counts of every label, exclusions, counts after sampling, start-view visibility."""
    labels = label_episodes(episodes, preset, variant, overrides)
    sel = select_samples(labels, variant, seed=seed)
    lengths = np.array([e.num_frames for e in episodes])
    out = {
        "episodes": len(episodes),
        "frames": {"mean": float(lengths.mean()), "min": int(lengths.min()), "max": int(lengths.max())},
        "samples": len(labels),
        "excluded": exclusion_counts(labels),
        "kept": int(labels.kept.sum()),
        "labels": label_counts(labels),
        "labels_kept": label_counts(labels, labels.kept),
        "sampling": sel.as_dict(),
        "priors": {p: int(sum(e.prior == p for e in episodes)) for p in ("front", "down", "front_right", "front_left")},
    }
    if visibility is not None:
        vis = [visibility(e) for e in episodes]
        known = [v for v in vis if v is not None]
        out["target_visible_at_start"] = {
            "share": (float(np.mean(known)) if known else None), "visible": int(sum(known)),
            "checked": len(known), "unknown": len(vis) - len(known),  # unknown: no scene to render (real data)
        }
    return out


def format_stats(stats: dict) -> str:
    """A readable table of the per-split statistics."""
    lines = []
    for split, s in stats.items():
        if split.startswith("_"):
            continue
        vis = s.get("target_visible_at_start", {})
        share = vis.get("share")
        lines.append(f"== {split}: {s['episodes']} episodes, {s['samples']} samples "
                     f"(excluded: {s['excluded']['unassigned']} unassigned, {s['excluded']['corridor_incompatible']} "
                     f"corridor_incompatible), {s['sampling']['samples_after']} after sampling; target visible at start: "
                     + (f"{100 * share:.1f}% of {vis['checked']}" if share is not None else "n/a"))
        lines.append(f"   priors: {s['priors']}")
        for col, counts in s["labels_kept"].items():
            lines.append(f"   {col:17s} " + "  ".join(f"{k}={v}" for k, v in counts.items() if v))
        lines.append("   after sampling   " + "  ".join(f"{k}={v}" for k, v in s["sampling"]["after"].items() if v))
    return "\n".join(lines)
