"""Each row of a study against a reference row (DBFly: ``full``), paired by seed and pooled over the
seeds both ran, as ``dbfly-eval compare`` computes it: per split and overall, the SR difference
(row minus reference) with its 95% bootstrap interval and the exact McNemar p on the discordant
episodes. A row without a seed in common with the reference is listed, not compared.
"""
from __future__ import annotations

import math

from ..evaluation.compare import compare_runs
from .render import DASH, compact
from .tables import SPLIT_NAMES, SPLITS, STUDIES, models_of, row_label

COLUMNS = (*SPLITS, "overall")


def runs_by_seed(jobs: list[dict]) -> dict[str, dict[int, str]]:
    """{key: {seed: run dir}}."""
    out: dict[str, dict[int, str]] = {}
    for j in jobs:
        out.setdefault(str(j["key"]), {})[int(j["seed"])] = str(j["dir"])
    return out


def study_contrasts(study: str, jobs: list[dict], reference: str = "full", n_boot: int = 2000, seed: int = 0) -> list[dict]:
    """Per row of ``study`` with runs (the reference excluded), in the study's order:
    {key, method, seeds (compared), unpaired (seeds of only one side), splits: compare_runs(...)}, and
    ``error`` where the runs' records could not be paired; none when the reference row has no run."""
    runs = runs_by_seed(jobs)
    model = models_of(jobs)
    ref = runs.get(reference, {})
    out: list[dict] = []
    if not ref:
        return out
    for key, prow, _ in STUDIES[study]:
        if key is None or key == reference or key not in runs:
            continue
        seeds = sorted(set(runs[key]) & set(ref))
        item = {"key": key, "method": row_label(key, prow, model.get(key)), "seeds": seeds,
                "unpaired": sorted(set(runs[key]) ^ set(ref)), "splits": {}}
        if seeds:
            try:  # a row whose records cannot be paired is shown with why, the other rows still compared
                item["splits"] = compare_runs([runs[key][s] for s in seeds], [ref[s] for s in seeds],
                                              metrics=("SR",), n_boot=n_boot, seed=seed)
            except (ValueError, TypeError, KeyError, OSError) as e:
                item["error"] = f"{type(e).__name__}: {e}"
        out.append(item)
    return out


def _p(p: float | None) -> str:
    return DASH if p is None or not math.isfinite(p) else (f"{p:.1g}" if p < 0.001 else f"{p:.3f}".rstrip("0").rstrip("."))


def signed(v: float) -> str:
    """compact() with a plus sign on a positive value: 9.33 -> "+9.3", -0.01 -> "0"."""
    s = compact(v)
    return s if s.startswith("-") or s == "0" else f"+{s}"


def contrast_cell(c: dict | None) -> str:
    """``-9.3 [-14.7, -4] p 0.001`` (pp, row minus reference); a dash where the split is missing."""
    if not c:
        return DASH
    lo, hi = c["ci"]
    return f"{signed(c['diff'])} [{signed(lo)}, {signed(hi)}] p {_p(c['p_value'])}"


def contrasts_markdown(study: str, items: list[dict], reference: str = "full") -> str:
    ref = next((row_label(k, r) for k, r, _ in STUDIES[study] if k == reference), reference)
    head = ["Method", "Seeds paired"] + [SPLIT_NAMES.get(s, s) if s != "overall" else "Overall" for s in COLUMNS]
    lines = [f"### SR against {ref}, paired by seed ({study})", "",
             "| " + " | ".join(head) + " |", "|" + "|".join([":---", "---:"] + ["---:"] * len(COLUMNS)) + "|"]
    for it in items:
        seeds = ", ".join(map(str, it["seeds"])) or "none"
        cells = [contrast_cell((it["splits"].get(s) or {}).get("SR")) for s in COLUMNS]
        lines.append("| " + " | ".join([it["method"], seeds] + cells) + " |")
    lines += ["", f"Each cell: the SR of the row minus {ref}'s in percentage points, over the episodes of the seeds both "
              "ran (each episode of each seed one paired unit), with its 95% paired bootstrap interval and the exact "
              "McNemar p on the episodes only one of the two solves; Overall pools the three test splits. "
              "Negative: the row does worse than the reference."]
    unpaired = [f"{it['method']} ({', '.join(map(str, it['unpaired']))})" for it in items if it["unpaired"]]
    if unpaired:
        lines.append(f"Seeds run by only one side, left out of the pairing: {'; '.join(unpaired)}.")
    failed = [f"{it['method']}: {it['error']}" for it in items if it.get("error")]
    if failed:
        lines.append(f"Not compared ({len(failed)} rows), their records could not be paired: {'; '.join(failed)}.")
    return "\n".join(lines) + "\n"
