"""One self-contained page per study, ``<study>/index.html``: the table (the layout of
``dbfly.report.render``, split names over their four metrics), its legend, the plots embedded
as base64 PNG, the MLflow runs (parent and one per job) and, per job, the commands that open
its recordings in the Rerun viewer. No script, no external file: it opens from disk or as an
MLflow artifact alike.
"""
from __future__ import annotations

import base64
from html import escape
from pathlib import Path

import pandas as pd

from .render import ARROW_TEXT, cell_parts, legend, recipe_note, seeds_text
from .tables import ARROWS, METRICS, SPLIT_NAMES, SPLITS, STUDY_TITLES, display_rows

CSS = """
body { font-family: system-ui, sans-serif; margin: 1.5rem auto; max-width: 1400px; color: #222; padding: 0 1rem; }
h1 { font-size: 1.4rem; } h2 { font-size: 1.15rem; margin-top: 2rem; }
table { border-collapse: collapse; font-size: 0.85rem; }
th, td { border: 1px solid #ccc; padding: 0.25rem 0.45rem; }
th { background: #f1f3f5; }
table.results td { text-align: right; white-space: nowrap; }
table.results td.method { text-align: left; }
table.results tr.paper td { color: #555; font-style: italic; background: #fafafa; }
table.results tr.ours td.method { font-weight: 600; }
table.results th.split { border-bottom: 2px solid #888; }
span.ci { color: #666; font-size: 0.85em; }
p.legend { font-size: 0.85rem; color: #444; max-width: 1100px; }
figure { margin: 1rem 0; } figure img { max-width: 100%; border: 1px solid #ddd; }
figcaption { font-size: 0.85rem; color: #444; }
code { background: #f4f4f4; padding: 0.05rem 0.3rem; font-size: 0.8rem; }
table.jobs { width: 100%; }
table.jobs td code { display: block; margin: 0.1rem 0; white-space: pre-wrap; word-break: break-all; }
"""


def _img(path: Path, alt: str) -> str:
    data = base64.b64encode(Path(path).read_bytes()).decode("ascii")
    return f'<img src="data:image/png;base64,{data}" alt="{escape(alt)}">'


def results_table(table: pd.DataFrame) -> str:
    rows = display_rows(table)
    h1 = ['<th rowspan="2">Method</th>', '<th rowspan="2">Seeds</th>'] + \
        [f'<th class="split" colspan="{len(METRICS)}">{escape(SPLIT_NAMES[s])}</th>' for s in SPLITS]
    h2 = [f"<th>{n} {ARROW_TEXT[ARROWS[n]]}</th>" for _ in SPLITS for n in METRICS]
    body = []
    for r in rows:
        tds = [f'<td class="method">{escape(r.label)}</td>', f'<td class="seeds">{escape(seeds_text(r))}</td>']
        for s in SPLITS:
            for n in METRICS:
                v, i = cell_parts(r.cells[(s, n)], r.source)
                tds.append(f"<td>{escape(v)}" + (f' <span class="ci">{escape(i)}</span>' if i else "") + "</td>")
        body.append(f'<tr class="{r.source}">' + "".join(tds) + "</tr>")
    return ('<table class="results" id="results">\n<thead>\n<tr>' + "".join(h1) + "</tr>\n<tr>" + "".join(h2) +
            "</tr>\n</thead>\n<tbody>\n" + "\n".join(body) + "\n</tbody>\n</table>")


def _code(s: str) -> str:
    return f"<code>{escape(s)}</code>"


def jobs_section(links: list[dict], mlflow: dict) -> str:
    parts = ["<h2>Runs</h2>"]
    parent, uri = mlflow.get("parent_run"), mlflow.get("uri")
    items = [f"<li>MLflow parent run: {_code(parent) if parent else 'none recorded'}</li>"]
    if uri:
        items.append(f"<li>Tracking store: {_code(uri)}; browse it with {_code('mlflow ui --backend-store-uri ' + uri)}</li>")
    base = mlflow.get("base")
    if base:
        items.append(f"<li>Paths are relative to {_code(base)}; <code>rerun</code> is the Rerun viewer "
                     "(<code>.venv/bin/rerun</code>).</li>")
    parts.append("<ul>" + "".join(items) + "</ul>")
    if not links:
        return "\n".join(parts + ["<p>No job of this study in the sweep.</p>"])
    rows = []
    for j in links:
        rerun = "".join(_code(c) for c in j["rerun"]) or "no recordings"
        rows.append("<tr>" + "".join([
            f"<td>{escape(j['method'])}</td>", f"<td>{_code(str(j['key']))}</td>", f"<td>{j['seed']}</td>",
            f"<td>{_code(j['dir'])}</td>", f"<td>{_code(j['run_id']) if j['run_id'] else '–'}</td>",
            f'<td class="rerun">{rerun}</td>']) + "</tr>")
    head = "".join(f"<th>{h}</th>" for h in ("Method", "Job", "Seed", "Run directory", "MLflow run",
                                              "Open the recordings in Rerun"))
    parts.append(f'<table class="jobs" id="jobs">\n<thead><tr>{head}</tr></thead>\n<tbody>\n' + "\n".join(rows) +
                 "\n</tbody>\n</table>")
    return "\n".join(parts)


def index_html(study: str, table: pd.DataFrame, plots: list[tuple[str, Path, str]], links: list[dict],
               mlflow: dict | None = None, source: str | None = None, recipes: dict[str, str] | None = None,
               contrasts: str | None = None) -> str:
    """The page: ``plots`` as (title, png path, caption); ``links`` from
    :func:`dbfly.report.runs.job_links`; ``mlflow`` {"parent_run", "uri", "base"}; ``recipes`` {key: recipe};
    ``contrasts``: the paired comparisons against the reference row, as Markdown (shown as text)."""
    num, title = STUDY_TITLES[study]
    rows = display_rows(table)
    figs = []
    for name, path, caption in plots:
        if path is not None and Path(path).is_file():
            figs.append(f"<figure>{_img(path, name)}<figcaption>{escape(caption)}</figcaption></figure>")
    out = ["<!DOCTYPE html>", '<html lang="en">', "<head>", '<meta charset="utf-8">',
           f"<title>{escape(f'{num}: {title}')}</title>", f"<style>{CSS}</style>", "</head>", "<body>",
           f"<h1>{escape(f'{num}: {title}')}</h1>"]
    if source:
        out.append(f'<p class="source">Sweep: {_code(source)}</p>')
    note = recipe_note(recipes, table.attrs.get("keys") or [])
    if note:
        out.append(f'<p class="recipe">{escape(note)}</p>')
    out += [results_table(table), f'<p class="legend">{escape(legend(study, rows))}</p>', "<h2>Plots</h2>"]
    out += figs or ["<p>No plot.</p>"]
    if contrasts:
        out += ["<h2>Against the reference, paired by seed</h2>", f'<pre class="contrasts">{escape(contrasts)}</pre>']
    out += [jobs_section(links, mlflow or {}), "</body>", "</html>", ""]
    return "\n".join(out)


def write_index(out_dir, study: str, table: pd.DataFrame, plots, links, mlflow=None, source=None, recipes=None,
                contrasts=None) -> Path:
    path = Path(out_dir) / "index.html"
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(index_html(study, table, plots, links, mlflow, source, recipes, contrasts), encoding="utf-8")
    return path
