"""A sweep's job directories as a report needs them: their metrics, their MLflow run ids and
the commands that open their recordings in the Rerun viewer.

A job directory holds ``config.json`` and ``metrics.json`` (finished), ``records/<split>.jsonl``
and ``recordings/<split>/*.rrd``. Its MLflow run id comes, first found: from a map given by
the caller (the parent run's ``dbfly.run_dir`` tags), from a ``mlflow_run_id`` file in the
directory, or from the last ``MLflow run <id> (parent <id>) at <uri>`` line of its log
(``train.log``, ``eval.log``), which also names the parent run and the tracking URI.
"""
from __future__ import annotations

import json
import re
import shlex
from pathlib import Path

from .tables import SPLITS, STUDIES, models_of, row_label

_RUN_LINE = re.compile(r"MLflow run ([0-9a-f]{32})(?: \(parent ([0-9a-f]{32}|None)\))?(?: at (\S+))?")
LOGS = ("train.log", "eval.log")
DEFAULT_RECIPE = "default"  # a run without recipe_name: its model's default recipe (conf/train, conf/model)


def jobs_from_dirs(dirs) -> tuple[list[dict], list[str]]:
    """One entry per finished job directory (config.json + metrics.json); the others are returned apart."""
    jobs, missing = [], []
    for d in sorted(Path(x) for x in dirs):
        if not (d / "metrics.json").is_file() or not (d / "config.json").is_file():
            missing.append(str(d))
            continue
        cfg = json.loads((d / "config.json").read_text())
        key = cfg.get("job_name") or cfg.get("variant", {}).get("name")
        jobs.append({"key": key, "seed": int(cfg.get("seed", 0)), "metrics": json.loads((d / "metrics.json").read_text()),
                     "dir": str(d), "recipe": cfg.get("recipe_name") or DEFAULT_RECIPE,
                     "model": (cfg.get("model") or {}).get("name")})
    return jobs, missing


def recipes_of(jobs: list[dict]) -> dict[str, str]:
    """{key: recipe} of the jobs; a key whose seeds ran under different recipes is refused, since
    its row would average two trainings (report each recipe from its own sweep directory)."""
    seen: dict[str, dict[str, list[str]]] = {}
    for j in jobs:
        seen.setdefault(str(j["key"]), {}).setdefault(j.get("recipe") or DEFAULT_RECIPE, []).append(str(j["dir"]))
    mixed = {k: v for k, v in seen.items() if len(v) > 1}
    if mixed:
        what = "; ".join(f"{k}: " + ", ".join(f"recipe {r} ({len(ds)} runs, e.g. {ds[0]})" for r, ds in sorted(v.items()))
                         for k, v in sorted(mixed.items()))
        raise ValueError(f"rows mixing recipes would average different trainings: {what}. "
                         "Give each recipe its own sweep directory (or a directory of links to its runs)")
    return {k: next(iter(v)) for k, v in seen.items()}


def mlflow_of_dir(d: Path) -> dict:
    """{"run_id", "parent", "uri"} of a job directory (None where unknown)."""
    out = {"run_id": None, "parent": None, "uri": None}
    f = d / "mlflow_run_id"
    if f.is_file() and f.read_text().strip():
        out["run_id"] = f.read_text().strip()
    for name in LOGS:
        log = d / name
        if not log.is_file():
            continue
        hits = _RUN_LINE.findall(log.read_text(errors="replace"))
        if hits:
            rid, parent, uri = hits[-1]
            out["run_id"] = out["run_id"] or rid
            out["parent"] = parent if parent and parent != "None" else None
            out["uri"] = uri or None
            break
    return out


def shown_path(p: Path, base: Path | None) -> str:
    """``p`` relative to ``base`` when inside it, else absolute."""
    p = Path(p).resolve()
    if base is not None:
        try:
            return str(p.relative_to(Path(base).resolve()))
        except ValueError:
            pass
    return str(p)


def rerun_commands(d: Path, base: Path | None = None) -> list[str]:
    """``rerun <dir>/recordings/<split>/*.rrd``, one per split with recordings (the paper's
    split order first)."""
    rec = Path(d) / "recordings"
    if not rec.is_dir():
        return []
    found = sorted((p for p in rec.iterdir() if p.is_dir() and any(p.glob("*.rrd"))),
                   key=lambda p: (SPLITS.index(p.name) if p.name in SPLITS else len(SPLITS), p.name))
    return [f"rerun {shlex.quote(shown_path(p, base))}/*.rrd" for p in found]


def job_links(jobs: list[dict], study: str | None = None, run_ids: dict | None = None,
              base: Path | None = None) -> list[dict]:
    """Per job of ``study`` (every job when None), in the study's row order then by seed:
    method, key, seed, dir (as shown), MLflow run id, parent and URI, Rerun commands."""
    rows = STUDIES[study] if study is not None else []
    order = {k: i for i, (k, _, _) in enumerate(rows) if k is not None}
    model = models_of(jobs)
    labels = {k: row_label(k, r, model.get(k)) for k, r, _ in rows if k is not None}
    chosen = [j for j in jobs if study is None or j["key"] in order]
    chosen.sort(key=lambda j: (order.get(j["key"], len(order)), str(j["key"]), int(j["seed"])))
    run_ids = run_ids or {}
    out = []
    for j in chosen:
        d = Path(j["dir"])
        ml = mlflow_of_dir(d)
        rid = run_ids.get(str(d.resolve())) or ml["run_id"]
        out.append({"method": labels.get(j["key"], str(j["key"])), "key": j["key"], "seed": int(j["seed"]),
                    "dir": shown_path(d, base), "run_id": rid, "parent": ml["parent"], "uri": ml["uri"],
                    "rerun": rerun_commands(d, base)})
    return out


def sample_records(jobs: list[dict], per_job: int = 2, split_glob: str = "test*.jsonl") -> list[dict]:
    """The first ``per_job`` Test records of each job, DBFly first, scripted baselines last;
    ids prefixed by the job's key and seed."""
    order = sorted(jobs, key=lambda j: (j["key"] != "full", j["key"] in ("random", "fixed", "expert"), str(j["key"]),
                                        int(j["seed"])))
    recs = []
    for j in order:
        for f in sorted((Path(j["dir"]) / "records").glob(split_glob)):
            lines = [ln for ln in f.read_text().splitlines() if ln.strip()][:per_job]
            recs += [dict(rec, id=f"{j['key']} s{j['seed']}: {rec['id']}") for rec in map(json.loads, lines)]
    return recs
