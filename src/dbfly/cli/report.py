"""`dbfly-report`: a sweep's jobs -> the paper's Tables 2-4 (ours beside the paper's numbers),
Markdown + booktabs LaTeX, and plots, under reports/<study>/ (and logged to MLflow).

    dbfly-report report.sweep_dir=outputs/multirun/dbfly-train/<time>         # run directories
    dbfly-report report.parent_run=<MLflow run id>                             # or the MLflow parent run
    dbfly-report report.sweep_dir=... report.studies=[table3_ablation]
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from .common import run_hydra, write_json

STUDY_NAMES = ("table2_comparison", "table3_ablation", "table4_sampling", "learner_levers")


def jobs_from_dirs(dirs) -> list[dict]:
    """One entry per finished job directory (config.json + metrics.json); others are counted."""
    jobs, missing = [], []
    for d in sorted(Path(x) for x in dirs):
        if not (d / "metrics.json").is_file() or not (d / "config.json").is_file():
            missing.append(str(d))
            continue
        cfg = json.loads((d / "config.json").read_text())
        key = cfg.get("job_name") or cfg.get("variant", {}).get("name")
        jobs.append({"key": key, "seed": int(cfg.get("seed", 0)), "metrics": json.loads((d / "metrics.json").read_text()),
                     "dir": str(d)})
    return jobs, missing


def sweep_job_dirs(sweep_dir: Path) -> list[Path]:
    """Hydra's numbered job directories of a multirun (finished or not)."""
    if not sweep_dir.is_dir():
        sys.exit(f"dbfly-report: sweep directory {sweep_dir} does not exist")
    return [p for p in sweep_dir.iterdir() if p.is_dir() and (p.name.split("_")[0].isdigit() or (p / "config.json").is_file())]


def parent_run_dirs(cfg: DictConfig, parent_run: str) -> list[str]:
    from ..tracking import mlflow_log as ml

    uri = ml.tracking_uri(cfg.tracking.uri, cfg.tracking.log_dir)
    df = ml.read_sweep(uri, parent_run)
    col = next((c for c in df.columns if c.endswith("dbfly.run_dir")), None)
    if col is None:
        sys.exit(f"dbfly-report: runs under {parent_run} carry no dbfly.run_dir tag")
    return [x for x in df[col].tolist() if x]


def task(cfg: DictConfig):
    from ..report.plots import plot_label_distribution, plot_sr_spl, plot_trajectories
    from ..report.tables import STUDIES, aggregate, load_paper_results, study_table, to_markdown, write_report

    r = cfg.report
    if r.get("sweep_dir"):
        dirs = sweep_job_dirs(Path(r.sweep_dir))
    elif r.get("parent_run"):
        dirs = parent_run_dirs(cfg, r.parent_run)
    else:
        sys.exit("dbfly-report: give report.sweep_dir=<multirun dir> or report.parent_run=<MLflow run id>")
    jobs, missing = jobs_from_dirs(dirs)
    if not jobs:
        sys.exit(f"dbfly-report: no finished job (metrics.json + config.json) under {r.get('sweep_dir') or r.parent_run}")
    agg = aggregate(jobs)
    paper = load_paper_results()
    keys = {j["key"] for j in jobs}
    studies = list(r.studies) if r.get("studies") else [s for s in STUDY_NAMES if keys & ({k for k, *_ in STUDIES[s]} - {"full"})]
    out_root = Path(r.out_dir)
    written = {"jobs": len(jobs), "unfinished_jobs": missing, "studies": {}}
    for study in studies:
        out = out_root / study
        files = write_report(study, agg, paper, out)
        files["sr_spl"] = plot_sr_spl(agg, study, out / "sr_spl.png")
        written["studies"][study] = {k: str(v) for k, v in files.items()}
        print(to_markdown(study_table(study, agg, paper), study))
        print()
    extra = out_root / (r.get("name") or "sweep")
    # sample episodes of the jobs that answer a maneuver (coloured by action), DBFly first
    order = sorted(jobs, key=lambda j: (j["key"] != "full", j["key"] in ("random", "fixed", "expert"), j["key"]))
    recs = []
    for j in order:
        for f in sorted((Path(j["dir"]) / "records").glob("test*.jsonl")):
            for line in f.read_text().splitlines()[:2]:
                if line.strip():
                    rec = json.loads(line)
                    recs.append(dict(rec, id=f"{j['key']}: {rec['id']}"))
    if recs:
        written["trajectories"] = str(plot_trajectories(recs, extra / "trajectories.png"))
    stats = next((p for p in (Path(x) for x in ([r.label_stats] if r.get("label_stats") else [])) if p.is_file()), None)
    if stats:
        written["labels"] = str(plot_label_distribution(json.loads(stats.read_text()), extra / "label_distribution.png"))
    write_json(extra / "report.json", written)
    if missing:
        print(f"note: {len(missing)} job directories without metrics.json were left out: {missing[:5]}")
    if r.get("parent_run") and cfg.tracking.enabled:
        from ..tracking import mlflow_log as ml
        from ..tracking.jobs import log_report

        log_report(ml.tracking_uri(cfg.tracking.uri, cfg.tracking.log_dir), r.parent_run, out_root)
    print(f"report written under {out_root}")
    return written


def main() -> None:
    run_hydra(task, sys.argv[1:], "dbfly-report", ["command=report"], config_name="report_app")


if __name__ == "__main__":
    main()
