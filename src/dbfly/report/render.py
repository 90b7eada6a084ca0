"""The study tables as text, in the paper's layout: one row per method (ours, then the paper's
"<method> (paper)" row), the columns SR, OSR, NE, SPL of Test, Test UO and Test US, and the
number of seeds of ours.

Our cells are compact: ``3 ±12.7`` (mean over seeds ± the half-width of the 95% t-interval,
two or more seeds) or ``8 [2, 16]`` (one seed: the 95% bootstrap interval over episodes), one
decimal, trailing ``.0`` dropped. The paper's numbers are printed as the paper prints them
(two decimals). A missing value is a dash.
"""
from __future__ import annotations

from pathlib import Path

import pandas as pd

from .tables import (
    ARROWS, METRICS, SPLIT_NAMES, SPLITS, STUDIES, STUDY_TITLES, Cell, Row, display_rows, episodes_note, has_paper,
    seeds_text, study_table,
)

DASH = "–"
ARROW_TEXT = {"up": "↑", "down": "↓"}


def compact(v: float) -> str:
    """One decimal without a trailing .0: 8.0 -> "8", 12.71 -> "12.7", -0.01 -> "0"."""
    s = f"{v:.1f}"
    if s in ("-0.0", "0.0"):
        return "0"
    return s[:-2] if s.endswith(".0") else s


def cell_parts(c: Cell, source: str) -> tuple[str, str]:
    """(value, interval) texts of a cell; interval "" where there is none."""
    if c.mean is None:
        return DASH, ""
    if source == "paper":
        return f"{c.mean:.2f}", ""
    if c.kind == "pm":
        return compact(c.mean), f"±{compact((c.hi - c.lo) / 2)}"
    if c.kind == "range":
        return compact(c.mean), f"[{compact(c.lo)}, {compact(c.hi)}]"
    return compact(c.mean), ""


def cell_text(c: Cell, source: str) -> str:
    v, i = cell_parts(c, source)
    return f"{v} {i}" if i else v


def column_names() -> list[str]:
    return [f"{SPLIT_NAMES[s]} {n} {ARROW_TEXT[ARROWS[n]]}" for s in SPLITS for n in METRICS]


def legend(study: str, rows: list[Row] | None = None) -> str:
    """What the rows and cells mean (and the episodes per seed when ``rows`` are given)."""
    num, _ = STUDY_TITLES[study]
    cells = ("Ours: the mean over seeds, ± the half-width of the 95% t-interval across seeds (two or more seeds) "
             "or [lo, hi] the 95% bootstrap interval over episodes (one seed); Seeds: how many seeds each of our "
             "rows averages. SR, OSR, SPL in %, NE in m; a dash is a value that is missing.")
    if STUDIES[study][0][2] == "levers" or (rows is not None and not any(r.source == "paper" for r in rows)):
        head = "No paper counterpart: every row is ours, on this project's procedural benchmark."
    else:
        head = (f"Rows marked (ours): this project's procedural benchmark; rows marked (paper): the DBFly paper's "
                f"{num} (UAV-VLN-FOV in AirSim), not comparable to ours in absolute terms. A method the paper "
                "reports but we do not run has only its (paper) row.")
    eps = episodes_note(rows) if rows else ""
    return " ".join(x for x in (head, cells, eps) if x)


JOB_DIR = Path(__file__).resolve().parents[1] / "conf" / "job"


def recipe_note(recipes: dict[str, str] | None, keys) -> str:
    """The training recipe of the study's rows: one name when they share it, else per row. A row run as a job
    (job=<row>, e.g. a lever) sets its job file's settings on top of the recipe, which the line says."""
    mine = {k: recipes[k] for k in keys if recipes and k in recipes}
    if not mine:
        return ""
    names = sorted(set(mine.values()))
    jobs = [k for k in mine if (JOB_DIR / f"{k}.yaml").is_file()]
    on_top = (f" Rows run as a job ({len(jobs)} of {len(mine)}) set their job file's settings on top of their recipe "
              "(conf/job/<row>.yaml).") if jobs else ""
    if len(names) == 1:
        return f"Recipe of every row: {names[0]}.{on_top}"
    return "Recipes by row: " + ", ".join(f"{k} ({r})" for k, r in mine.items()) + "." + on_top


def _md_escape(s: str) -> str:
    return str(s).replace("|", "\\|")


def to_markdown(table: pd.DataFrame, study: str, recipes: dict[str, str] | None = None) -> str:
    """A pipe table: Method, Seeds, then SR/OSR/NE/SPL of each split; the legend below. The rows'
    training recipe above it when ``recipes`` ({key: recipe}) is given."""
    num, title = STUDY_TITLES[study]
    rows = display_rows(table)
    head = ["Method", "Seeds"] + column_names()
    note = recipe_note(recipes, table.attrs.get("keys") or [])
    lines = [f"### {num}: {title}", ""] + ([note, ""] if note else []) + ["| " + " | ".join(head) + " |",
             "|" + "|".join([":---"] + ["---:"] * (len(head) - 1)) + "|"]
    for r in rows:
        cells = [_md_escape(r.label), seeds_text(r)] + [cell_text(r.cells[(s, n)], r.source) for s in SPLITS for n in METRICS]
        lines.append("| " + " | ".join(cells) + " |")
    lines += ["", legend(study, rows), ""]
    return "\n".join(lines)


_TEX = {"\\": r"\textbackslash{}", "&": r"\&", "%": r"\%", "$": r"\$", "#": r"\#", "_": r"\_",
        "{": r"\{", "}": r"\}", "~": r"\textasciitilde{}", "^": r"\textasciicircum{}"}


def latex_escape(s: str) -> str:
    return "".join(_TEX.get(c, c) for c in str(s))


def _cell_tex(c: Cell, source: str) -> str:
    v, i = cell_parts(c, source)
    if v == DASH:
        return "--"
    if i.startswith("±"):
        return f"{v}{{\\scriptsize$\\pm${i[1:]}}}"
    return f"{v}{{\\scriptsize{i}}}" if i else v


def to_latex(table: pd.DataFrame, study: str, recipes: dict[str, str] | None = None) -> str:
    """A booktabs table like the paper's: Methods, Seeds, then Test / Test UO / Test US with
    SR OSR NE SPL each; the paper's rows below ours, DBFly set apart by a rule. Needs
    \\usepackage{booktabs,multirow}."""
    num, title = STUDY_TITLES[study]
    rows = display_rows(table)
    nm = len(METRICS)
    arrow = {"up": r"\textuparrow", "down": r"\textdownarrow"}
    first = "Methods" if study == "table2_comparison" else "Strategies"
    out = [r"% requires \usepackage{booktabs} and \usepackage{multirow}",
           r"\begin{table*}", r"\centering", r"\scriptsize", r"\setlength{\tabcolsep}{3pt}",
           r"\begin{tabular}{lc" + "c" * (len(SPLITS) * nm) + "}", r"  \toprule"]
    r1 = [rf"\multirow{{2}}{{*}}{{\textbf{{{first}}}}}", r"\multirow{2}{*}{Seeds}"] + \
        [rf"\multicolumn{{{nm}}}{{c}}{{{SPLIT_NAMES[s]}}}" for s in SPLITS]
    out.append("  " + " & ".join(r1) + r" \\")
    out.append("  " + " ".join(rf"\cmidrule(lr){{{3 + i * nm}-{2 + (i + 1) * nm}}}" for i in range(len(SPLITS))))
    out.append("  " + " & ".join(["", ""] + [f"{n} {arrow[ARROWS[n]]}" for _ in SPLITS for n in METRICS]) + r" \\")
    out.append(r"  \midrule")
    keys = table.attrs.get("keys") or []
    apart = "full" if len(keys) > 1 and keys[-1] == "full" else None  # the paper sets DBFly apart
    for i, r in enumerate(rows):
        if apart and i > 0 and r.key == apart and rows[i - 1].key != apart:
            out.append(r"  \midrule")
        cells = [latex_escape(r.label), latex_escape(seeds_text(r)).replace("–", "--")]
        cells += [_cell_tex(r.cells[(s, n)], r.source) for s in SPLITS for n in METRICS]
        out.append("  " + " & ".join(cells) + r" \\")
    what = f"ours and the paper's {num}" if has_paper(table) else "ours"
    note = recipe_note(recipes, keys)
    out += [r"  \bottomrule", r"\end{tabular}",
            rf"\caption{{{latex_escape(title)} ({what}). {latex_escape(' '.join(x for x in (note, legend(study, rows)) if x))}}}",
            rf"\label{{tab:{study}}}", r"\end{table*}", ""]
    return "\n".join(out).replace("\u00b1", r"$\pm$").replace("–", "--")


def write_report(study: str, agg: pd.DataFrame | None, paper: pd.DataFrame | None, out_dir: str | Path,
                 recipes: dict[str, str] | None = None) -> dict[str, Path]:
    """Write ``<out_dir>/<study>.md`` and ``<out_dir>/<study>.tex``; returns {"md": path, "tex": path}."""
    table = study_table(study, agg, paper)
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    paths = {"md": out / f"{study}.md", "tex": out / f"{study}.tex"}
    paths["md"].write_text(to_markdown(table, study, recipes), encoding="utf-8")
    paths["tex"].write_text(to_latex(table, study, recipes), encoding="utf-8")
    return paths
