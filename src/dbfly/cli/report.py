"""`dbfly-report`: a sweep's jobs -> the paper's Tables 2-4 (our rows and the paper's, per method),
Markdown + booktabs LaTeX, plots and one self-contained index.html per study (tables, plots, MLflow
run ids, Rerun commands), under reports/<study>/ (and logged to MLflow).

    dbfly-report report.sweep_dir=outputs/multirun/dbfly-train/<time>         # run directories
    dbfly-report report.parent_run=<MLflow run id>                             # or the MLflow parent run
    dbfly-report report.sweep_dir=... report.studies=[table3_ablation]
"""
from __future__ import annotations

import json
import sys
from pathlib import Path

from omegaconf import DictConfig

from .common import run_hydra, write_json

STUDY_NAMES = ("table2_comparison", "table3_ablation", "table4_sampling", "learner_levers")


def sweep_job_dirs(sweep_dir: Path) -> list[Path]:
    """Hydra's numbered job directories of a multirun (finished or not)."""
    if not sweep_dir.is_dir():
        sys.exit(f"dbfly-report: sweep directory {sweep_dir} does not exist")
    return [p for p in sweep_dir.iterdir() if p.is_dir() and (p.name.split("_")[0].isdigit() or (p / "config.json").is_file())]


def parent_run_dirs(cfg: DictConfig, parent_run: str) -> tuple[list[str], dict[str, str]]:
    """The run directories of the runs under ``parent_run`` and {resolved dir: run id}."""
    from ..tracking import mlflow_log as ml

    uri = ml.tracking_uri(cfg.tracking.uri, cfg.tracking.log_dir)
    df = ml.read_sweep(uri, parent_run)
    # the run directory: a dbfly.run_dir column where the reader gives tags, else the logged param paths.run_dir
    col = next((c for c in df.columns if c.endswith("dbfly.run_dir")), None) or \
        ("params.paths.run_dir" if "params.paths.run_dir" in df.columns else None)
    if col is None:
        sys.exit(f"dbfly-report: runs under {parent_run} carry no run directory (tag dbfly.run_dir, param paths.run_dir)")
    pairs = [(d, rid) for d, rid in zip(df[col].tolist(), df["run_id"].tolist()) if d]
    return [d for d, _ in pairs], {str(Path(d).resolve()): rid for d, rid in pairs}


def _mlflow_info(cfg: DictConfig, links: list[dict], base: Path) -> dict:
    """Parent run and tracking URI for the page: given, else the sweep's marker, else the jobs' logs."""
    from ..tracking.mlflow_log import read_parent_marker

    r = cfg.report
    parent = r.get("parent_run") or (read_parent_marker(r.sweep_dir) if r.get("sweep_dir") else None)
    parent = parent or next((j["parent"] for j in links if j.get("parent")), None)
    uri = cfg.tracking.uri or next((j["uri"] for j in links if j.get("uri")), None)
    if uri is None and r.get("parent_run"):
        from ..tracking.mlflow_log import tracking_uri

        uri = tracking_uri(None, cfg.tracking.log_dir)
    return {"parent_run": parent, "uri": uri, "base": str(base)}


def task(cfg: DictConfig):
    from ..report.contrasts import contrasts_markdown, study_contrasts
    from ..report.html import write_index
    from ..report.plots import plot_label_distribution, plot_sr_spl, plot_trajectories
    from ..report.render import to_markdown, write_report
    from ..report.runs import job_links, jobs_from_dirs, recipes_of, sample_records
    from ..report.tables import STUDIES, aggregate, load_paper_results, study_table

    r = cfg.report
    run_ids: dict[str, str] = {}
    if r.get("sweep_dir"):
        dirs = sweep_job_dirs(Path(r.sweep_dir))
        if r.get("parent_run") and cfg.tracking.enabled:
            try:  # the jobs' run ids from the parent's tags (else from the jobs' logs)
                run_ids = parent_run_dirs(cfg, r.parent_run)[1]
            except (Exception, SystemExit) as e:  # noqa: BLE001 - the page then shows the logs' ids
                print(f"note: no run ids from MLflow parent run {r.parent_run}: {e}")
    elif r.get("parent_run"):
        dirs, run_ids = parent_run_dirs(cfg, r.parent_run)
    else:
        sys.exit("dbfly-report: give report.sweep_dir=<multirun dir> or report.parent_run=<MLflow run id>")
    jobs, missing = jobs_from_dirs(dirs)
    if not jobs:
        sys.exit(f"dbfly-report: no finished job (metrics.json + config.json) under {r.get('sweep_dir') or r.parent_run}")
    try:
        recipes = recipes_of(jobs)
    except ValueError as e:
        sys.exit(f"dbfly-report: {e}")
    agg = aggregate(jobs)
    paper = load_paper_results()
    keys = {j["key"] for j in jobs}
    studies = list(r.studies) if r.get("studies") else [s for s in STUDY_NAMES if keys & ({k for k, *_ in STUDIES[s]} - {"full"})]
    out_root = Path(r.out_dir)
    base = Path(cfg.paths.root_dir)
    written = {"jobs": len(jobs), "unfinished_jobs": missing, "recipes": recipes, "studies": {}}
    extra = out_root / (r.get("name") or "sweep")
    # sample episodes of the jobs that answer a maneuver (coloured by action), DBFly first
    recs = sample_records(jobs)
    if recs:
        written["trajectories"] = str(plot_trajectories(recs, extra / "trajectories.png"))
    stats = next((p for p in (Path(x) for x in ([r.label_stats] if r.get("label_stats") else [])) if p.is_file()), None)
    if stats:
        written["labels"] = str(plot_label_distribution(json.loads(stats.read_text()), extra / "label_distribution.png"))
    for study in studies:
        out = out_root / study
        files = write_report(study, agg, paper, out, recipes)
        files["sr_spl"] = plot_sr_spl(agg, study, out / "sr_spl.png")
        table = study_table(study, agg, paper)
        links = job_links(jobs, study, run_ids, base)
        ours = [j for j in jobs if j["key"] in {lk["key"] for lk in links}]
        plots = [("SR and SPL", files["sr_spl"], "SR and SPL of this study's runs per split: the mean over seeds, "
                  "95% intervals as error bars, each bar labelled with its value.")]
        own = sample_records(ours)
        if own:
            files["trajectories"] = plot_trajectories(own, out / "trajectories.png")
            plots.append(("Sample trajectories", files["trajectories"], "Top-down flown paths of Test episodes of this "
                          "study's runs (north up), each segment coloured by the action decided there."))
        if written.get("labels"):
            plots.append(("Label distribution", Path(written["labels"]), "Action labels before and after sampling "
                          "(the sweep's training data)."))
        contrasts = None
        items = study_contrasts(study, jobs, str(r.compare_to), int(r.n_boot), int(cfg.seed)) if r.get("compare_to") else []
        if items:
            contrasts = contrasts_markdown(study, items, str(r.compare_to))
            (out / "contrasts.md").write_text(contrasts, encoding="utf-8")
            write_json(out / "contrasts.json", {"reference": str(r.compare_to), "rows": items})
            files["contrasts"] = out / "contrasts.md"
            failed = [it["key"] for it in items if it.get("error")]
            written.setdefault("contrasts_not_compared", {})[study] = failed
            if failed:
                print(f"note: {len(failed)} rows of {study} not compared against {r.compare_to} (see contrasts.md): {failed}")
        files["html"] = write_index(out, study, table, plots, links, _mlflow_info(cfg, links, base),
                                    source=str(r.get("sweep_dir") or f"MLflow parent run {r.parent_run}"), recipes=recipes,
                                    contrasts=contrasts)
        written["studies"][study] = {k: str(v) for k, v in files.items()}
        print(to_markdown(table, study, recipes))
        print()
        if contrasts:
            print(contrasts)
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
