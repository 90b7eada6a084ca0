"""The paper's Tables 2-4 with our numbers beside the paper's.

Inputs: the paper's numbers (``resources/paper_results.csv``: table,row,split,SR,OSR,NE,SPL)
and our jobs, one metrics dict per (variant or policy key, seed) as written by
``dbfly.evaluation.metrics.metrics_by_split``. Nothing is invented: a row, split or value
that is missing on either side stays NaN and is printed as a dash.

Intervals of ours: with two or more seeds the 95% t-interval of the mean across seeds; with
one seed the job's own 95% bootstrap interval over episodes (SR_ci, OSR_ci, SPL_ci; NE has
none). SR, OSR, SPL are percent, NE metres, as in the paper.
"""
from __future__ import annotations

import math
from importlib import resources
from pathlib import Path

import numpy as np
import pandas as pd

METRICS = ("SR", "OSR", "NE", "SPL")
ARROWS = {"SR": "up", "OSR": "up", "NE": "down", "SPL": "up"}
SPLITS = ("test", "unobject", "unscene")  # ours, in the paper's column order
SPLIT_NAMES = {"test": "Test", "unobject": "Test UO", "unscene": "Test US"}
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
        ("full", "Pretrained tiny base (default)", "levers"),
        ("full_dagger", "Pretrained base + 1 DAgger round", "levers"),
        ("full_lr1e-3", "Pretrained base, fine-tuned at lr 1e-3", "levers"),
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

# Two-sided 95% Student t quantiles t_{0.975, df}, df = 1..30.
_T975 = (12.7062, 4.3027, 3.1824, 2.7764, 2.5706, 2.4469, 2.3646, 2.3060, 2.2622, 2.2281,
         2.2010, 2.1788, 2.1604, 2.1448, 2.1314, 2.1199, 2.1098, 2.1009, 2.0930, 2.0860,
         2.0796, 2.0739, 2.0687, 2.0639, 2.0595, 2.0555, 2.0518, 2.0484, 2.0452, 2.0423)
_Z975 = 1.959963984540054


def t975(df: int) -> float:
    """t_{0.975, df}: the table for df <= 30, the Cornish-Fisher expansion beyond (error < 1e-4)."""
    if df < 1:
        raise ValueError(f"degrees of freedom must be >= 1, got {df}")
    if df <= len(_T975):
        return _T975[df - 1]
    z, v = _Z975, float(df)
    return (z + (z**3 + z) / (4 * v) + (5 * z**5 + 16 * z**3 + 3 * z) / (96 * v**2)
            + (3 * z**7 + 19 * z**5 + 17 * z**3 - 15 * z) / (384 * v**3))


def row_label(key: str | None, paper_row: str) -> str:
    return LABELS.get(key, paper_row) if key is not None else paper_row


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
    with one seed), plus end_reasons summed over seeds. A split with no numeric SR (not a
    split dict) is skipped.
    """
    groups: dict[tuple[str, str], list[tuple[int, dict]]] = {}
    seen: set[tuple[str, int]] = set()
    for j in jobs:
        key, seed = str(j["key"]), int(j["seed"])
        if (key, seed) in seen:
            raise ValueError(f"job {key!r} seed {seed} given twice")
        seen.add((key, seed))
        for split, m in (j.get("metrics") or {}).items():
            if isinstance(m, dict) and m.get("SR") is not None:
                groups.setdefault((key, split), []).append((seed, m))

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
               "ci_kind": "t" if len(items) >= 2 else "bootstrap", "end_reasons": ends}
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
        [f"{n}{s}" for n in METRICS for s in ("", "_lo", "_hi", "_sd")] + ["end_reasons"]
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
    labels = [row_label(k, r) for k, r, _ in rows]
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


# ----------------------------------------------------------------------------- rendering
def _num(v) -> bool:
    return v is not None and isinstance(v, (int, float, np.floating, np.integer)) and math.isfinite(v)


def _ours_parts(table, label, split, name):
    """(mean, interval text kind, lo, hi) of one of our cells; kind: 'pm', 'range' or None."""
    m = table.loc[label, (split, name, "ours")]
    lo, hi = table.loc[label, (split, name, "lo")], table.loc[label, (split, name, "hi")]
    n = table.loc[label, (split, "n_seeds", "ours")]
    if not _num(m):
        return None, None, None, None
    if _num(lo) and _num(hi):
        return m, ("pm" if _num(n) and n >= 2 else "range"), lo, hi
    return m, None, None, None


DASH = "–"


def _fmt_md(table, label, split, name) -> str:
    m, kind, lo, hi = _ours_parts(table, label, split, name)
    if m is None:
        return DASH
    if kind == "pm":
        return f"{m:.2f} ± {(hi - lo) / 2:.2f}"
    if kind == "range":
        return f"{m:.2f} [{lo:.2f}, {hi:.2f}]"
    return f"{m:.2f}"


def _fmt_paper(v) -> str:
    return f"{v:.2f}" if _num(v) else DASH


def _seeds_episodes(table, label) -> tuple[str, str]:
    seeds = [table.loc[label, (s, "n_seeds", "ours")] for s in SPLITS]
    eps = [table.loc[label, (s, "N", "ours")] for s in SPLITS]
    known = sorted({int(x) for x in seeds if _num(x)})
    s = DASH if not known else "/".join(str(x) for x in known)
    e = DASH if not any(_num(x) for x in eps) else "/".join(str(int(x)) if _num(x) else DASH for x in eps)
    return s, e


def legend(study: str) -> str:
    num, _ = STUDY_TITLES[study]
    if STUDIES[study][0][2] == "levers":  # a study of ours alone
        return ("No paper counterpart (the paper's columns are empty). Ours: the procedural benchmark; the mean over seeds "
                "with \u00b1 the half-width of the 95% t-interval across seeds (two or more seeds) or [lo, hi] the 95% "
                "bootstrap interval over episodes (one seed). SR, OSR, SPL in %, NE in m; a dash is a value that is missing.")
    return (f"Paper numbers: the DBFly paper's Tables 2-4 ({num} here; UAV-VLN-FOV in AirSim). "
            "Ours: this project's procedural benchmark, not comparable to the paper's in absolute terms. "
            "Ours are the mean over seeds with \u00b1 the half-width of the 95% t-interval across seeds "
            "(two or more seeds) or [lo, hi] the 95% bootstrap interval over episodes (one seed). "
            "SR, OSR, SPL in %, NE in m; a dash is a value that is missing.")


def _md_escape(s: str) -> str:
    return str(s).replace("|", "\\|")


def to_markdown(table: pd.DataFrame, study: str) -> str:
    """A plain pipe table: per split and metric our cell, then the paper's; then seeds and episodes."""
    num, title = STUDY_TITLES[study]
    arrow = {"up": "↑", "down": "↓"}
    head = ["Method"]
    for split in SPLITS:
        for name in METRICS:
            head += [f"{SPLIT_NAMES[split]} {name} {arrow[ARROWS[name]]}", f"{SPLIT_NAMES[split]} {name} (paper)"]
    head += ["Seeds", "Episodes (Test/UO/US)"]
    lines = [f"### {num}: {title}", "", "| " + " | ".join(head) + " |",
             "|" + "|".join([":---"] + ["---:"] * (len(head) - 1)) + "|"]
    for label in table.index:
        cells = [_md_escape(label)]
        for split in SPLITS:
            for name in METRICS:
                cells += [_fmt_md(table, label, split, name), _fmt_paper(table.loc[label, (split, name, "paper")])]
        cells += list(_seeds_episodes(table, label))
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", legend(study), ""]
    return "\n".join(lines)


_TEX = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
        "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def latex_escape(s: str) -> str:
    return "".join(_TEX.get(c, c) for c in str(s))


def _fmt_tex(table, label, split, name) -> str:
    m, kind, lo, hi = _ours_parts(table, label, split, name)
    if m is None:
        return "--"
    if kind == "pm":
        return f"{m:.2f}{{\\scriptsize$\\pm${(hi - lo) / 2:.2f}}}"
    if kind == "range":
        return f"{m:.2f}{{\\scriptsize[{lo:.2f}, {hi:.2f}]}}"
    return f"{m:.2f}"


def to_latex(table: pd.DataFrame, study: str) -> str:
    """A booktabs table like the paper's: Test / Test UO / Test US, each SR OSR NE SPL with
    our value and the paper's. Needs \\usepackage{booktabs,multirow}."""
    num, title = STUDY_TITLES[study]
    per_split = 2 * len(METRICS)
    ncols = 1 + len(SPLITS) * per_split
    arrow = {"up": r"\textuparrow", "down": r"\textdownarrow"}
    first = "Methods" if study == "table2_comparison" else "Strategies"
    out = [r"% requires \usepackage{booktabs} and \usepackage{multirow}",
           r"\begin{table*}", r"\centering", r"\scriptsize", r"\setlength{\tabcolsep}{2pt}",
           r"\begin{tabular}{l" + "c" * (ncols - 1) + "}", r"  \toprule"]
    r1 = [rf"\multirow{{3}}{{*}}{{\textbf{{{first}}}}}"] + \
        [rf"\multicolumn{{{per_split}}}{{c}}{{{SPLIT_NAMES[s]}}}" for s in SPLITS]
    out.append("  " + " & ".join(r1) + r" \\")
    out.append("  " + " ".join(rf"\cmidrule(lr){{{2 + i * per_split}-{1 + (i + 1) * per_split}}}"
                               for i in range(len(SPLITS))))
    r2 = [""] + [rf"\multicolumn{{2}}{{c}}{{{n} {arrow[ARROWS[n]]}}}" for _ in SPLITS for n in METRICS]
    out.append("  " + " & ".join(r2) + r" \\")
    out.append("  " + " ".join(rf"\cmidrule(lr){{{c}-{c + 1}}}" for c in range(2, ncols, 2)))
    out.append("  " + " & ".join([""] + ["ours", "paper"] * (len(SPLITS) * len(METRICS))) + r" \\")
    out.append(r"  \midrule")
    labels = list(table.index)
    keys = table.attrs.get("keys") or [None] * len(labels)
    for i, label in enumerate(labels):
        if i == len(labels) - 1 and i > 0 and keys[i] == "full":
            out.append(r"  \midrule")  # the paper sets DBFly apart
        cells = [latex_escape(label)]
        for split in SPLITS:
            for name in METRICS:
                p = table.loc[label, (split, name, "paper")]
                cells += [_fmt_tex(table, label, split, name), f"{p:.2f}" if _num(p) else "--"]
        out.append("  " + " & ".join(cells) + r" \\")
    out += [r"  \bottomrule", r"\end{tabular}",
            rf"\caption{{{latex_escape(title)} (our runs beside the paper's {num}). {latex_escape(legend(study))}}}",
            rf"\label{{tab:{study}}}", r"\end{table*}", ""]
    return "\n".join(out).replace("\u00b1", r"$\pm$")


def write_report(study: str, agg: pd.DataFrame | None, paper: pd.DataFrame | None, out_dir: str | Path) -> dict[str, Path]:
    """Write ``<out_dir>/<study>.md`` and ``<out_dir>/<study>.tex``; returns {"md": path, "tex": path}."""
    table = study_table(study, agg, paper)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"md": out / f"{study}.md", "tex": out / f"{study}.tex"}
    paths["md"].write_text(to_markdown(table, study), encoding="utf-8")
    paths["tex"].write_text(to_latex(table, study), encoding="utf-8")
    return paths
