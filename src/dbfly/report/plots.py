"""Report plots, rendered off-screen with matplotlib's Agg canvas (no pyplot, no display).

- :func:`plot_sr_spl`: grouped bars of SR and SPL per variant and split, interval error bars,
  a 0-100 % axis (or tighter) that stays readable when every value is 0;
- :func:`plot_trajectories`: top-down flown paths (north up, east right), each segment
  coloured by the action decided at that step;
- :func:`plot_label_distribution`: action counts before and after sampling.
"""
from __future__ import annotations

import math
from pathlib import Path

import numpy as np
from matplotlib import colormaps
from matplotlib.backends.backend_agg import FigureCanvasAgg
from matplotlib.collections import LineCollection
from matplotlib.figure import Figure
from matplotlib.lines import Line2D

from ..vocab import ACTIONS
from .tables import SPLIT_NAMES, SPLITS, STUDIES, models_of, row_label

_UNKNOWN = "(none)"


def _save(fig: Figure, path) -> Path:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    FigureCanvasAgg(fig)
    fig.savefig(path, dpi=110)
    return path


def _action_colors(names) -> dict:
    tab = colormaps["tab10"]
    palette = [tab(i) for i in (0, 1, 2, 9, 4, 5, 6, 8)] + [colormaps["Dark2"](i) for i in range(8)]
    known = list(ACTIONS) + sorted(set(names) - set(ACTIONS) - {_UNKNOWN})
    colors = {a: palette[i % len(palette)] for i, a in enumerate(known)}  # no red (target) nor grey
    colors[_UNKNOWN] = (0.75, 0.75, 0.75, 1.0)
    return colors


# ----------------------------------------------------------------------------- SR / SPL bars
def _value_label(m: float) -> str:
    s = f"{m:.1f}"
    return "0" if s in ("0.0", "-0.0") else (s[:-2] if s.endswith(".0") else s)


def percent_axis_top(values) -> float:
    """The top of a 0-based percent axis: 100 where every value is 0 or missing (an empty
    chart then still reads as 0-100 %), else the largest value (interval ends included) plus
    a tenth for the bar labels, at least 10 and at most 100."""
    vals = [float(v) for v in values if v is not None and math.isfinite(v)]
    peak = max(vals, default=0.0)
    if peak <= 0:
        return 100.0
    return float(min(100.0, max(10.0, math.ceil(peak * 1.1 / 5.0) * 5.0)))


def sr_spl_figure(agg, study: str | None) -> Figure:
    """The figure of :func:`plot_sr_spl` (not saved)."""
    if study is not None:
        if study not in STUDIES:
            raise KeyError(f"unknown study {study!r}; known: {list(STUDIES)}")
        model = models_of(agg.to_dict("records")) if agg is not None and len(agg) and "model" in agg else {}
        rows = [(k, row_label(k, r, model.get(k))) for k, r, _ in STUDIES[study] if k is not None]
    else:
        rows = [(k, k) for k in dict.fromkeys(agg["key"])] if agg is not None and len(agg) else []
    idx = agg.set_index(["key", "split"]) if agg is not None and len(agg) else None
    present = [(k, lab) for k, lab in rows if idx is not None and k in idx.index.get_level_values(0)]
    splits = [s for s in SPLITS if idx is not None and s in idx.index.get_level_values(1)]

    fig = Figure(figsize=(max(6.0, 1.3 * len(present) * 2 + 2), 4.2))
    axes = fig.subplots(1, 2, squeeze=False)[0]
    width = 0.8 / max(1, len(splits))
    x = np.arange(len(present))
    for ax, name in zip(axes, ("SR", "SPL")):
        shown, mvals = [], []
        for j, split in enumerate(splits):
            means, err = [], [[], []]
            for key, _ in present:
                if (key, split) in idx.index:
                    r = idx.loc[(key, split)]
                    m, lo, hi = float(r[name]), float(r[f"{name}_lo"]), float(r[f"{name}_hi"])
                else:
                    m = lo = hi = math.nan
                means.append(m)  # NaN: no bar (a missing run is not a zero)
                ok = math.isfinite(m) and math.isfinite(lo) and math.isfinite(hi)
                err[0].append(max(0.0, m - lo) if ok else 0.0)
                err[1].append(max(0.0, hi - m) if ok else 0.0)
                shown += [m, hi if ok else math.nan]
                mvals.append(m)
            xs = x + (j - (len(splits) - 1) / 2) * width
            ax.bar(xs, means, width, yerr=np.array(err), capsize=3, label=SPLIT_NAMES.get(split, split))
            for xi, m in zip(xs, means):  # every bar says its value: a 0 is seen, not guessed
                ax.text(xi, m if math.isfinite(m) else 0, _value_label(m) if math.isfinite(m) else "n/a", ha="center",
                        va="bottom", fontsize=6, rotation=90 if not math.isfinite(m) else 0,
                        bbox={"boxstyle": "square,pad=0.1", "fc": "white", "ec": "none", "alpha": 0.7})
        ax.set_xticks(x, [lab for _, lab in present], rotation=30, ha="right", fontsize=8)
        ax.set_ylabel(f"{name} (%)")
        ax.set_title(name)
        ax.set_ylim(0, percent_axis_top(shown))
        ax.grid(axis="y", alpha=0.3)
        finite = [v for v in mvals if math.isfinite(v)]
        if not present:
            ax.text(0.5, 0.5, "no data", ha="center", va="center", transform=ax.transAxes)
        elif finite and max(abs(v) for v in finite) == 0:
            ax.text(0.5, 0.55, f"all {name} values are 0 %", ha="center", va="center", transform=ax.transAxes,
                    fontsize=11, color="firebrick")
    if splits:
        axes[0].legend(fontsize=8, loc="upper right")
    fig.suptitle(f"{study or 'all runs'}: mean over seeds, 95% intervals")
    fig.tight_layout()
    return fig


def plot_sr_spl(agg, study: str | None, path) -> Path:
    """Grouped bars of SR and SPL (one panel each): groups are the study's rows we ran (all
    keys of ``agg`` when ``study`` is None), bars the splits, each labelled with its value;
    error bars are the intervals of :func:`dbfly.report.tables.aggregate` (none where the
    interval is missing). The percent axis starts at 0 and ends at :func:`percent_axis_top`;
    a panel whose values are all 0 says so."""
    return _save(sr_spl_figure(agg, study), path)


# ----------------------------------------------------------------------------- trajectories
def plot_trajectories(records, path, max_episodes: int = 6) -> Path:
    """Top-down flown paths of the first ``max_episodes`` records: y (east) on the horizontal
    axis, x (north) on the vertical. Segment i (pose i -> pose i+1) has the colour of the
    action of decision i; the start is a circle, the target a star; the title gives the
    episode, success or failure, and the end reason."""
    recs = list(records)[:max(0, int(max_episodes))]
    n = max(1, len(recs))
    ncols = min(3, n)
    nrows = math.ceil(n / ncols)
    actions_seen = set()
    segs_of = []
    for r in recs:
        pos = np.asarray(r["positions"], float).reshape(-1, 3)
        acts = [(d or {}).get("action") if isinstance(d, dict) else None for d in (r.get("decisions") or [])]
        names = [(acts[i] if i < len(acts) and acts[i] is not None else _UNKNOWN) for i in range(len(pos) - 1)]
        actions_seen.update(names)
        segs_of.append((pos, names))
    colors = _action_colors(actions_seen)

    fig = Figure(figsize=(4.2 * ncols, 4.0 * nrows + 0.6))
    axes = fig.subplots(nrows, ncols, squeeze=False).ravel()
    for ax in axes[len(recs):]:
        ax.set_axis_off()
    if not recs:
        axes[0].text(0.5, 0.5, "no episodes", ha="center", va="center", transform=axes[0].transAxes)
    for ax, r, (pos, names) in zip(axes, recs, segs_of):
        xy = pos[:, [1, 0]]  # (east, north)
        if len(xy) >= 2:
            ax.add_collection(LineCollection(np.stack([xy[:-1], xy[1:]], axis=1),
                                             colors=[colors[a] for a in names], linewidths=2))
        ax.plot(xy[:1, 0], xy[:1, 1], "o", color="black", ms=6, label="start")
        tgt = np.asarray(r["target"], float).reshape(3)
        ax.plot([tgt[1]], [tgt[0]], "*", color="red", ms=14, label="target")
        pts = np.vstack([xy, [[tgt[1], tgt[0]]]])
        mid, span = (pts.min(0) + pts.max(0)) / 2, float((pts.max(0) - pts.min(0)).max())
        half = span / 2 + max(2.0, 0.08 * span)  # a square view: north and east at the same scale
        ax.set_xlim(mid[0] - half, mid[0] + half)
        ax.set_ylim(mid[1] - half, mid[1] + half)
        ax.set_aspect("equal")
        ok = r.get("success")
        verdict = "success" if ok is True else ("failure" if ok is False else "outcome unknown")
        extra = f", {r['end_reason']}" if r.get("end_reason") else ""
        fd = r.get("final_distance")
        extra += f", {float(fd):.1f} m" if fd is not None else ""
        ax.set_title(f"{r.get('id', '?')}: {verdict}{extra}", fontsize=9, color="green" if ok is True else
                     ("firebrick" if ok is False else "black"))
        ax.set_xlabel("y east (m)")
        ax.set_ylabel("x north (m)")
        ax.grid(alpha=0.3)
    order = [a for a in list(ACTIONS) + sorted(actions_seen - set(ACTIONS)) if a in actions_seen]
    handles = [Line2D([], [], color=colors[a], lw=2, label=a) for a in order]
    handles += [Line2D([], [], ls="", marker="o", color="black", label="start"),
                Line2D([], [], ls="", marker="*", color="red", ms=10, label="target")]
    fig.legend(handles=handles, loc="lower center", ncol=min(6, len(handles)), fontsize=8, frameon=False)
    fig.tight_layout(rect=(0, 0.6 / (4.0 * nrows + 0.6) + 0.03, 1, 1))
    return _save(fig, path)


# ----------------------------------------------------------------------------- labels
def plot_label_distribution(stats: dict, path, split: str = "train", log: bool = False) -> Path:
    """Action counts before vs after sampling of ``split``, from a label_stats.json-like dict
    ``{split: {"sampling": {"before": {action: n}, "after": {action: n}}}}``."""
    if split not in stats or "sampling" not in (stats[split] or {}):
        have = [s for s, v in stats.items() if isinstance(v, dict) and "sampling" in v]
        raise KeyError(f"no sampling statistics for split {split!r}; splits with them: {have}")
    samp = stats[split]["sampling"]
    before, after = dict(samp.get("before") or {}), dict(samp.get("after") or {})
    names = [a for a in ACTIONS if a in before or a in after] + sorted((set(before) | set(after)) - set(ACTIONS))
    b = np.array([int(before.get(a, 0)) for a in names])
    a = np.array([int(after.get(a, 0)) for a in names])
    fig = Figure(figsize=(max(6.0, 0.9 * len(names) + 2), 4.2))
    ax = fig.subplots()
    x = np.arange(len(names))
    w = 0.4
    for off, vals, lab in ((-w / 2, b, f"before ({b.sum()})"), (w / 2, a, f"after ({a.sum()})")):
        bars = ax.bar(x + off, vals, w, label=lab)
        ax.bar_label(bars, labels=[str(v) for v in vals], fontsize=7, padding=1)
    ax.set_xticks(x, names, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel("samples")
    if log:
        ax.set_yscale("log")
    ax.set_title(f"{split}: action labels before and after sampling")
    ax.legend(fontsize=8)
    ax.grid(axis="y", alpha=0.3)
    fig.tight_layout()
    return _save(fig, path)
