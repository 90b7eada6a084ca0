"""The paper's Tables 2-4 as data: our numbers and the paper's, per method, split and metric.

Inputs: the paper's numbers (``resources/paper_results.csv``: table,row,split,SR,OSR,NE,SPL)
and our jobs, one metrics dict per (variant or policy key, seed) as written by
``dbfly.evaluation.metrics.metrics_by_split``. Nothing is invented: a row, split or value
that is missing on either side stays NaN and is printed as a dash.

Intervals of ours: with two or more seeds the 95% t-interval of the mean across seeds; with
one seed the job's own 95% bootstrap interval over episodes (SR_ci, OSR_ci, SPL_ci; NE has
none). SR, OSR, SPL are percent, NE metres, as in the paper.

:func:`display_rows` gives the rows a reader sees (ours, then the paper's, per method);
``dbfly.report.render`` writes them as Markdown and LaTeX, ``dbfly.report.html`` as a page.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

from ..evaluation.seed_level import t975
from ..vocab import EVAL_SPLITS
from ..vocab import SPLIT_NAMES as VOCAB_SPLIT_NAMES

METRICS = ("SR", "OSR", "NE", "SPL")
ARROWS = {"SR": "up", "OSR": "up", "NE": "down", "SPL": "up"}
SPLITS = EVAL_SPLITS  # ours, in the paper's column order
SPLIT_NAMES = {s: VOCAB_SPLIT_NAMES[s] for s in SPLITS}
PAPER_SPLITS = {"test": "test", "unobject": "test_uo", "unscene": "test_us"}  # ours -> CSV

# (our variant/policy key, paper row, paper table) in the paper's row order. A key of None
# is a paper row we do not run (its "ours" cells stay NaN).
STUDIES: dict[str, list[tuple[str | None, str, str]]] = {
    "table2_comparison": [
        ("random", "Random", "comparison"),
        ("fixed", "Fixed", "comparison"),
        (None, "Qwen2.5-VL-7B (zero-shot)", "comparison"),
        ("zero_shot", "Qwen3-VL-8B (zero-shot)", "comparison"),
        ("traveluav_style", "TravelUAV", "comparison"),
        ("dg3vln_style", "3DG-VLN", "comparison"),
        ("full", "DBFly", "comparison"),
    ],
    "table3_ablation": [
        ("wo_vgsd", "w/o VGSD", "ablation"),
        ("wo_smdc", "w/o SMDC", "ablation"),
        ("wo_corr", "w/o Corr", "ablation"),
        ("wo_stop", "w/o Stop", "ablation"),
        ("full", "DBFly", "ablation"),
    ],
    "table4_sampling": [
        ("wo_cv", "w/o C&V", "sampling"),
        ("wo_cvs", "w/o C&V&S", "sampling"),
        ("wo_s", "w/o S", "sampling"),
        ("full", "DBFly", "sampling"),
    ],
    # the embedded learner's levers (issue 12): no paper counterpart, the paper cells stay empty
    "learner_levers": [
        ("full_random_init", "Random-init tiny model", "levers"),
        ("full", "Pretrained tiny base (recipe=plain)", "levers"),
        ("full_dagger", "Pretrained base + 1 DAgger round", "levers"),
        ("full_lr1e-3", "Pretrained base, fine-tuned at lr 1e-3", "levers"),
        ("full_dense_base", "Base pretrained with dense grounding", "levers"),
        ("full_conv_dense", "Conv patch stem + dense grounding base", "levers"),
        ("full_conv_dense_lr1e-3", "Conv patch stem + dense grounding base, lr 1e-3", "levers"),
        ("full_conv_dense_grounded", "Conv + dense base, lr 1e-3, grounding terms in fine-tuning", "levers"),
        ("full_grounded", "Pretrained base, lr 1e-3, grounding terms in fine-tuning", "levers"),
        ("full_conv_dense_target", "Conv + dense base, lr 1e-3, target term only", "levers"),
        ("full_conv_dense_dense", "Conv + dense base, lr 1e-3, dense term only", "levers"),
        ("full_conv_dense_grounded_dagger", "Conv + dense base, lr 1e-3, grounding terms, 1 DAgger round", "levers"),
        ("full_conv_dense_grounded_dagger2", "Conv + dense base, lr 1e-3, grounding terms, 2 DAgger rounds", "levers"),
        ("full_conv_dense_grounded_dagger_teacher", "Conv + dense base, lr 1e-3, grounding terms, 1 DAgger round, "
         "teacher step after a wrong stop", "levers"),
        ("full_conv_dense_grounded_dagger_wide", "Conv + dense base, lr 1e-3, grounding terms, 1 DAgger round, "
         "4x train episodes", "levers"),
        ("full_conv_dense_grounded_dagger_x2", "Conv + dense base, lr 1e-3, grounding terms, 1 DAgger round, "
         "2x samples and flights", "levers"),
        ("full_frozen_vision", "Conv + dense base, lr 1e-3, target term, 1 DAgger round, vision tower frozen",
         "levers"),
        ("full_192px", "Conv + dense base, lr 1e-3, grounding terms, 1 DAgger round, 192 px views", "levers"),
        ("full_pretrain_x4", "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, 1 DAgger round",
         "levers"),
        ("full_pretrain_x8", "Conv + dense base pretrained on 8x the worlds, lr 1e-3, grounding terms, 1 DAgger round",
         "levers"),
        ("full_decimals1", "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, 1 DAgger round, "
         "waypoints to 1 decimal", "levers"),
        ("full_decimals1_x2", "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, 1 DAgger round, "
         "waypoints to 1 decimal, 2x samples and flights", "levers"),
        ("full_decimals1_teacher", "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, "
         "1 DAgger round, waypoints to 1 decimal, teacher step after a wrong stop", "levers"),
        ("full_decimals1_dw10", "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, "
         "1 DAgger round, waypoints to 1 decimal, decision weight 10", "levers"),
        ("full_decimals1_tw3", "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms "
         "(target term 3x), 1 DAgger round, waypoints to 1 decimal", "levers"),
        ("full_decimals1_dw2p5", "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, "
         "1 DAgger round, waypoints to 1 decimal, decision weight 2.5", "levers"),
        ("full_decimals1_prior50", "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, "
         "1 DAgger round, waypoints to 1 decimal, direction prior dropout 0.5", "levers"),
        ("full_decimals1_mirror", "Conv + dense base pretrained on 4x the worlds, lr 1e-3, grounding terms, "
         "1 DAgger round, waypoints to 1 decimal, mirror augmentation 0.5", "levers"),
    ],
}
STUDY_TITLES = {
    "table2_comparison": ("Table 2", "Comparison with baseline methods"),
    "table3_ablation": ("Table 3", "Ablation study of the deliberation components"),
    "table4_sampling": ("Table 4", "Ablation study of the sampling strategy"),
    "learner_levers": ("Levers", "The embedded learner's levers (no paper counterpart)"),
}
# Row labels that differ from the paper's row name: our re-implementations "in the style of".
LABELS = {"traveluav_style": "TravelUAV-style (ours)", "dg3vln_style": "3DG-VLN-style (ours)"}

# The zero-shot row evaluates whatever base its run loaded (the embedded setting: the tiny pretrained base), so
# it is named after that model; only Qwen3-VL-8B's run is the paper's row.
ZERO_SHOT_MODELS = {"qwen3vl_8b": "Qwen3-VL-8B", "qwen25vl_7b": "Qwen2.5-VL-7B", "tiny": "Tiny pretrained base",
                    "dbfly_release": "DBFly release checkpoint"}


def row_label(key: str | None, paper_row: str, model: str | None = None) -> str:
    """The row's label: the paper's row name, ours "in the style of", the zero-shot row by its run's model."""
    if key == "zero_shot" and model and model != "qwen3vl_8b":
        names = " / ".join(ZERO_SHOT_MODELS.get(m, m) for m in model.split("/"))
        return f"{names}, zero-shot (ours)"
    return LABELS.get(key, paper_row) if key is not None else paper_row


def models_of(rows) -> dict[str, str]:
    """{key: model name} of jobs or aggregate rows (several models of one key joined by "/")."""
    seen: dict[str, set] = {}
    for r in rows:
        for m in str(r.get("model") or "").split("/"):
            if m:
                seen.setdefault(str(r["key"]), set()).add(m)
    return {k: "/".join(sorted(v)) for k, v in seen.items()}


# ----------------------------------------------------------------------------- paper numbers
def load_paper_results(path: str | Path | None = None) -> pd.DataFrame:
    """The paper's Tables 2-4 as a DataFrame (table,row,split,SR,OSR,NE,SPL); default: the packaged CSV."""
    if path is None:
        src = resources.files("dbfly").joinpath("resources", "paper_results.csv")
        with resources.as_file(src) as p:
            df = pd.read_csv(p)
    else:
        df = pd.read_csv(path)
    missing = {"table", "row", "split", *METRICS} - set(df.columns)
    if missing:
        raise ValueError(f"paper results {path or 'resources/paper_results.csv'}: missing columns {sorted(missing)}")
    for m in METRICS:
        df[m] = pd.to_numeric(df[m], errors="raise").astype(float)
    dup = df.duplicated(["table", "row", "split"])
    if dup.any():
        raise ValueError(f"paper results: duplicated (table, row, split): {df.loc[dup, ['table', 'row', 'split']].values.tolist()}")
    return df


# ----------------------------------------------------------------------------- our jobs
def _value(m: dict, name: str) -> float:
    v = m.get(name)
    return float(v) if v is not None else math.nan


def aggregate(jobs: list[dict]) -> pd.DataFrame:
    """Per (key, split): mean over seeds of SR/OSR/NE/SPL with a 95% interval.

    ``jobs``: ``[{"key": str, "seed": int, "metrics": {split: {...}}}, ...]``. Columns: key,
    split, n_seeds, seeds, N (episodes of one job; the smallest if the seeds differ),
    N_total (over seeds), ci_kind ("t" across seeds, "bootstrap" over episodes for a single
    seed), and per metric the mean ``M``, ``M_lo``, ``M_hi`` and ``M_sd`` (across seeds; NaN
    with one seed), plus end_reasons summed over seeds and the runs' model (names joined by "/"). A split with no numeric SR (not a
    split dict) is skipped.
    """
    groups: dict[tuple[str, str], list[tuple[int, dict]]] = {}
    models: dict[str, set] = {}
    seen: set[tuple[str, int]] = set()
    for j in jobs:
        key, seed = str(j["key"]), int(j["seed"])
        if (key, seed) in seen:
            raise ValueError(f"job {key!r} seed {seed} given twice")
        seen.add((key, seed))
        for split, m in (j.get("metrics") or {}).items():
            if isinstance(m, dict) and m.get("SR") is not None:
                groups.setdefault((key, split), []).append((seed, m))
                models.setdefault(key, set()).add(str(j.get("model") or ""))

    order = {s: i for i, s in enumerate(SPLITS)}
    rows = []
    for (key, split), items in sorted(groups.items(), key=lambda kv: (kv[0][0], order.get(kv[0][1], 99), kv[0][1])):
        items.sort(key=lambda x: x[0])
        ns = [int(m["N"]) for _, m in items if m.get("N") is not None]
        ends: dict[str, int] = {}
        for _, m in items:
            for r, c in (m.get("end_reasons") or {}).items():
                ends[r] = ends.get(r, 0) + int(c)
        row = {"key": key, "split": split, "n_seeds": len(items), "seeds": tuple(s for s, _ in items),
               "N": min(ns) if ns else np.nan, "N_total": sum(ns) if ns else np.nan,
               "ci_kind": "t" if len(items) >= 2 else "bootstrap", "end_reasons": ends,
               "model": "/".join(sorted(m for m in models.get(key, ()) if m))}
        for name in METRICS:
            vals = np.array([_value(m, name) for _, m in items])
            vals = vals[np.isfinite(vals)]
            mean = float(vals.mean()) if vals.size else math.nan
            lo = hi = sd = math.nan
            if len(items) >= 2:
                if vals.size >= 2:
                    sd = float(vals.std(ddof=1))
                    half = t975(vals.size - 1) * sd / math.sqrt(vals.size)
                    lo, hi = mean - half, mean + half
            else:
                ci = items[0][1].get(f"{name}_ci")
                if ci is not None and len(ci) == 2 and None not in ci:
                    lo, hi = float(ci[0]), float(ci[1])
            row.update({name: mean, f"{name}_lo": lo, f"{name}_hi": hi, f"{name}_sd": sd})
        rows.append(row)
    cols = ["key", "split", "n_seeds", "seeds", "N", "N_total", "ci_kind"] + \
        [f"{n}{s}" for n in METRICS for s in ("", "_lo", "_hi", "_sd")] + ["end_reasons", "model"]
    return pd.DataFrame(rows, columns=cols)


# ----------------------------------------------------------------------------- paper layout
def _columns() -> pd.MultiIndex:
    cols = []
    for split in SPLITS:
        for name in METRICS:
            cols += [(split, name, f) for f in ("ours", "lo", "hi", "paper")]
        cols += [(split, "n_seeds", "ours"), (split, "N", "ours")]
    return pd.MultiIndex.from_tuples(cols, names=["split", "metric", "field"])


def study_table(study: str, agg: pd.DataFrame | None, paper: pd.DataFrame | None = None) -> pd.DataFrame:
    """One paper table: rows in the paper's order (index: row label), columns
    (split, metric, field) with split in test/unobject/unscene, metric in SR/OSR/NE/SPL
    (fields ours, lo, hi, paper) or n_seeds/N (field ours). Missing values are NaN.
    ``attrs`` holds the study, the keys and the paper rows."""
    if study not in STUDIES:
        raise KeyError(f"unknown study {study!r}; known: {list(STUDIES)}")
    if paper is None:
        paper = load_paper_results()
    rows = STUDIES[study]
    ours = agg.set_index(["key", "split"]) if agg is not None and len(agg) else None
    pap = paper.set_index(["table", "row", "split"])
    if not pap.index.is_unique:
        raise ValueError("paper results: duplicated (table, row, split)")
    model = models_of(agg.to_dict("records")) if agg is not None and len(agg) and "model" in agg else {}
    labels = [row_label(k, r, model.get(k)) for k, r, _ in rows]
    if len(set(labels)) != len(labels):
        raise ValueError(f"study {study}: duplicated row labels {labels}")
    out = pd.DataFrame(np.nan, index=pd.Index(labels, name="method"), columns=_columns())
    for label, (key, prow, ptable) in zip(labels, rows):
        for split in SPLITS:
            p = (ptable, prow, PAPER_SPLITS[split])
            if p in pap.index:
                for name in METRICS:
                    out.loc[label, (split, name, "paper")] = pap.loc[p, name]
            if key is not None and ours is not None and (key, split) in ours.index:
                o = ours.loc[(key, split)]
                for name in METRICS:
                    out.loc[label, (split, name, "ours")] = o[name]
                    out.loc[label, (split, name, "lo")] = o[f"{name}_lo"]
                    out.loc[label, (split, name, "hi")] = o[f"{name}_hi"]
                out.loc[label, (split, "n_seeds", "ours")] = o["n_seeds"]
                out.loc[label, (split, "N", "ours")] = o["N"]
    out.attrs.update(study=study, keys=[k for k, _, _ in rows], paper_rows=[r for _, r, _ in rows],
                     paper_table=rows[0][2])
    return out


# ----------------------------------------------------------------------------- display rows
def _num(v) -> bool:
    return v is not None and isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v)


@dataclass(frozen=True)
class Cell:
    """One shown value: ``mean`` (None: missing) with its interval. ``kind`` "pm": the 95%
    t-interval across seeds (shown as ± its half-width), "range": one seed's 95% bootstrap
    interval over episodes (shown as [lo, hi]), None: no interval (NE of one seed; the paper's)."""
    mean: float | None
    lo: float | None = None
    hi: float | None = None
    kind: str | None = None


@dataclass(frozen=True)
class Row:
    """One shown row: ours (``source`` "ours", with seeds and episodes per split) or the paper's."""
    label: str
    source: str
    key: str | None
    cells: dict  # (split, metric) -> Cell
    seeds: tuple = ()  # distinct seed counts over the splits we ran
    episodes: tuple = ()  # episodes per seed of each split (None where not run)


def has_paper(table: pd.DataFrame) -> bool:
    return bool(table.loc[:, (slice(None), slice(None), "paper")].notna().any().any())


def _ours_cell(table, label, split, name) -> Cell:
    m = table.loc[label, (split, name, "ours")]
    if not _num(m):
        return Cell(None)
    lo, hi = table.loc[label, (split, name, "lo")], table.loc[label, (split, name, "hi")]
    n = table.loc[label, (split, "n_seeds", "ours")]
    if _num(lo) and _num(hi):
        return Cell(float(m), float(lo), float(hi), "pm" if _num(n) and n >= 2 else "range")
    return Cell(float(m))


def display_rows(table: pd.DataFrame) -> list[Row]:
    """The rows a reader sees, in the paper's order: per method our row (a method we do not run
    has none), then the paper's row "<paper row> (paper)" (a method the paper lacks has none).
    Where the study has paper numbers our rows are marked "(ours)"."""
    paper = has_paper(table)
    keys = table.attrs.get("keys") or [None] * len(table)
    prows = table.attrs.get("paper_rows") or list(table.index)
    out = []
    for label, key, prow in zip(table.index, keys, prows):
        if key is not None:
            seeds = sorted({int(table.loc[label, (s, "n_seeds", "ours")]) for s in SPLITS
                            if _num(table.loc[label, (s, "n_seeds", "ours")])})
            eps = tuple(int(x) if _num(x) else None for x in (table.loc[label, (s, "N", "ours")] for s in SPLITS))
            shown = label if not paper or label.endswith("(ours)") else f"{label} (ours)"
            out.append(Row(shown, "ours", key, {(s, n): _ours_cell(table, label, s, n) for s in SPLITS for n in METRICS},
                           tuple(seeds), eps))
        pcells = {(s, n): Cell(float(v) if _num(v) else None)
                  for s in SPLITS for n in METRICS for v in [table.loc[label, (s, n, "paper")]]}
        if any(c.mean is not None for c in pcells.values()):
            out.append(Row(f"{prow} (paper)", "paper", key, pcells))
    return out


def seeds_text(row: Row) -> str:
    return "/".join(str(x) for x in row.seeds) if row.seeds else ("" if row.source == "paper" else "–")


def episodes_note(rows: list[Row]) -> str:
    """Episodes per seed of our rows: one sentence when all rows agree, else per row."""
    ours = [r for r in rows if r.source == "ours" and any(e is not None for e in r.episodes)]
    if not ours:
        return ""
    def per(e):
        return "/".join("–" if x is None else str(x) for x in e)
    if len({r.episodes for r in ours}) == 1:
        e = ours[0].episodes
        return "Episodes per seed: " + ", ".join(f"{SPLIT_NAMES[s]} {'–' if x is None else x}"
                                                 for s, x in zip(SPLITS, e)) + "."
    return "Episodes per seed (Test/UO/US): " + "; ".join(f"{r.label} {per(r.episodes)}" for r in ours) + "."
