"""MLflow tracking: one run per job (``dbfly-train`` / ``dbfly-eval``), one parent run per sweep.

Every function takes the tracking URI and talks to MLflow through its own ``MlflowClient``:
no global active run, so jobs in parallel processes or threads never share state.
Default store: ``sqlite:///<log_dir>/mlflow.db`` (MLflow 3 deprecates the ``./mlruns``
file store), artifacts beside it under ``<log_dir>/mlartifacts/<experiment>/``.

Sweeps: the launcher calls :func:`create_parent_run` before the jobs start and hands the
id on (env var ``DBFLY_MLFLOW_PARENT_RUN_ID`` or the file ``<sweep dir>/mlflow_parent_run_id``,
see :func:`parent_run_id`); each job calls :func:`start_job_run` (nested through the
``mlflow.parentRunId`` tag, in the parent's experiment), trains with :func:`lightning_logger`
attached to that run, then :func:`log_job` and :func:`finish_run`. Create the parent (or
any run) once before starting parallel jobs.

The client, its SQLite lock retries and the store URIs: tracking/mlflow_client.py.
"""
from __future__ import annotations

import functools
import json
import logging
import os
import tempfile
import time
from pathlib import Path
from typing import Any

from .mlflow_client import (LOCK_RETRIES, Client, artifact_root, is_locked, open_store, retry, safe_name,  # noqa: F401
                            sqlite_db, tracking_uri)
from .mlflow_flat import (_BAD_KEY, _param_str, _tags, flatten_metrics, flatten_params,  # noqa: F401
                          git_revision, label_stats_rows)

PARENT_ENV = "DBFLY_MLFLOW_PARENT_RUN_ID"
PARENT_MARKER = "mlflow_parent_run_id"
PARENT_TAG = "mlflow.parentRunId"
GIT_TAG = "mlflow.source.git.commit"
EPISODE_COLUMNS = ("id", "success", "oracle_success", "final_distance", "path_length",
                   "expert_path_length", "steps", "end_reason", "parse_failures")
_log = logging.getLogger(__name__)


# ------------------------------------------------------------------------- runs
def get_or_create_experiment(uri: str, name: str) -> str:
    """Id of experiment ``name``, created if missing (restored if deleted).

    SQLite stores get ``artifact_location = <log_dir>/mlartifacts/<name>``; other stores let
    the server choose. A concurrent create by another process is caught and re-read."""
    from mlflow.exceptions import MlflowException
    from mlflow.protos.databricks_pb2 import RESOURCE_ALREADY_EXISTS, ErrorCode

    client = Client(uri)
    exp = client.get_experiment_by_name(name)
    if exp is not None:
        if exp.lifecycle_stage == "deleted":
            client.restore_experiment(exp.experiment_id)
        return exp.experiment_id
    db = sqlite_db(uri)
    location = f"{artifact_root(db.parent)}/{safe_name(name)}" if db else None
    try:
        return client.create_experiment(name, artifact_location=location)
    except MlflowException as e:
        if e.error_code != ErrorCode.Name(RESOURCE_ALREADY_EXISTS):
            raise
        exp = client.get_experiment_by_name(name)  # another process won the race
        if exp is None:
            raise
        return exp.experiment_id


def create_parent_run(uri: str, experiment: str, sweep_name: str, tags: dict | None = None) -> str:
    """Create the parent run of a sweep in experiment (name) ``experiment``; returns its id.

    It stays RUNNING until :func:`finish_run` is called on it."""
    exp_id = get_or_create_experiment(uri, experiment)
    all_tags = {"dbfly.role": "sweep", "dbfly.sweep": sweep_name, **(tags or {})}
    run = Client(uri).create_run(exp_id, tags=_tags(all_tags), run_name=sweep_name)
    return run.info.run_id


def write_parent_marker(sweep_dir, run_id: str) -> Path:
    """Write ``<sweep_dir>/mlflow_parent_run_id`` (atomic replace) and return its path."""
    d = Path(sweep_dir)
    d.mkdir(parents=True, exist_ok=True)
    path = d / PARENT_MARKER
    tmp = path.with_name(f"{PARENT_MARKER}.{os.getpid()}.tmp")
    tmp.write_text(run_id + "\n")
    os.replace(tmp, path)
    return path


def read_parent_marker(sweep_dir) -> str | None:
    """The run id in ``<sweep_dir>/mlflow_parent_run_id``, or None if there is none."""
    path = Path(sweep_dir) / PARENT_MARKER
    try:
        return path.read_text().strip() or None
    except FileNotFoundError:
        return None


def parent_run_id(sweep_dir=None) -> str | None:
    """The parent run id of this job: ``$DBFLY_MLFLOW_PARENT_RUN_ID``, else the sweep dir's marker."""
    env = os.environ.get(PARENT_ENV, "").strip()
    if env:
        return env
    return read_parent_marker(sweep_dir) if sweep_dir is not None else None


def start_job_run(uri: str, experiment: str, run_name: str, parent_run_id: str | None = None,
                  tags: dict | None = None) -> str:
    """Create the run of one job; returns its id. With ``parent_run_id`` the run is nested
    (tag ``mlflow.parentRunId``) and goes into the parent's experiment (the MLflow UI nests
    runs only within one experiment), whatever ``experiment`` says."""
    client = Client(uri)
    all_tags = {"dbfly.role": "job", **(tags or {})}
    if parent_run_id:
        exp_id = client.get_run(parent_run_id).info.experiment_id  # raises for a stale id
        all_tags[PARENT_TAG] = parent_run_id
    else:
        exp_id = get_or_create_experiment(uri, experiment)
    return client.create_run(exp_id, tags=_tags(all_tags), run_name=run_name).info.run_id


def finish_run(uri: str, run_id: str, status: str = "FINISHED") -> None:
    """Terminate a run with ``status`` (FINISHED, FAILED or KILLED)."""
    if status not in ("FINISHED", "FAILED", "KILLED"):
        raise ValueError(f"finish_run: status must be FINISHED, FAILED or KILLED, got {status!r}")
    Client(uri).set_terminated(run_id, status)


def _log_params(client: Client, run_id: str, params: dict[str, str], summary: dict) -> None:
    from mlflow.entities import Param
    from mlflow.utils.validation import MAX_ENTITY_KEY_LENGTH, MAX_PARAM_VAL_LENGTH, MAX_PARAMS_TAGS_PER_BATCH

    existing = client.get_run(run_id).data.params
    todo = []
    for k, v in params.items():
        k = _BAD_KEY.sub("_", k)
        if len(k) > MAX_ENTITY_KEY_LENGTH:
            summary["params_key_too_long"].append(k)
            continue
        if len(v) > MAX_PARAM_VAL_LENGTH:
            v = v[:MAX_PARAM_VAL_LENGTH]
            summary["params_truncated"].append(k)
        if k in existing:  # already logged (earlier call, Lightning hparams): MLflow params are immutable
            if existing[k] != v:
                summary["param_conflicts"].append(k)
            continue
        todo.append(Param(k, v))
    for i in range(0, len(todo), MAX_PARAMS_TAGS_PER_BATCH):
        client.log_batch(run_id, params=todo[i:i + MAX_PARAMS_TAGS_PER_BATCH])
    summary["params"] = len(todo)


def _log_table(client: Client, run_id: str, df, artifact_file: str) -> None:
    """``MlflowClient.log_table`` once; a re-log replaces the file (log_table would append rows)."""
    from mlflow.utils.mlflow_tags import MLFLOW_LOGGED_ARTIFACTS

    if artifact_file not in {f.path for f in client.list_artifacts(run_id)}:
        try:
            client.raw.log_table(run_id, df, artifact_file)  # not retried whole: it appends
            return
        except Exception as e:  # noqa: BLE001
            if not is_locked(e):
                raise
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / artifact_file
        df.to_json(path, orient="split", index=False, date_format="iso")  # log_table's format
        client.log_artifact(run_id, str(path))
    tags = json.loads(client.get_run(run_id).data.tags.get(MLFLOW_LOGGED_ARTIFACTS, "[]"))
    if {"path": artifact_file, "type": "table"} not in tags:
        client.set_tag(run_id, MLFLOW_LOGGED_ARTIFACTS, json.dumps(tags + [{"path": artifact_file, "type": "table"}]))


def _dir_mb(path: Path) -> float:
    return sum(f.stat().st_size for f in path.rglob("*") if f.is_file()) / 2**20


def log_job(uri: str, run_id: str, run_dir, config: dict, variant_flags: dict | None = None,
            git_rev: str | None = None, recordings_max: int = 5, dir_max_mb: float | None = 4096) -> dict:
    """Log one job's run directory into run ``run_id``; returns a summary of what was logged.

    Params: ``config`` flattened (values truncated to MLflow's limit; keys already logged
    with another value are skipped and listed in ``param_conflicts``) and ``variant.<flag>``
    (they win over the config's own ``variant.*``); artifact ``config.json``. Tag
    ``mlflow.source.git.commit``. Metrics from ``metrics.json`` (see :func:`flatten_metrics`).
    Tables ``episodes_<split>.json`` (columns :data:`EPISODE_COLUMNS`) and, if
    ``label_stats.json`` exists, ``label_stats_table.json``. Artifacts: ``records/``,
    ``metrics.json``, ``label_stats.json``, the first ``recordings_max`` recordings of each
    split by name (``recordings/<split>/``; list in ``recordings.json``) and ``adapter/`` /
    ``model/`` unless larger than ``dir_max_mb`` (then listed in ``skipped``)."""
    import pandas as pd
    from mlflow.entities import Metric
    from mlflow.utils.validation import MAX_METRICS_PER_BATCH

    if not isinstance(config, dict):  # an OmegaConf DictConfig
        from omegaconf import OmegaConf

        config = OmegaConf.to_container(config, resolve=True)
    run_dir = Path(run_dir)
    client = Client(uri)
    s: dict[str, Any] = {"run_id": run_id, "params": 0, "param_conflicts": [], "params_truncated": [],
                         "params_key_too_long": [], "metrics": 0, "tables": [], "artifacts": [],
                         "recordings": {}, "recordings_total": {}, "missing": [], "skipped": [],
                         "git_revision": git_rev}
    params = flatten_params(config)
    flags = {f"variant.{k}": _param_str(v) for k, v in (variant_flags or {}).items()}
    _log_params(client, run_id, {**{k: v for k, v in params.items() if k not in flags}, **flags}, s)
    client.log_text(run_id, json.dumps(config, indent=2, default=str), "config.json")
    s["artifacts"].append("config.json")
    client.set_tag(run_id, "dbfly.run_dir", str(run_dir.resolve()))
    if git_rev:
        client.set_tag(run_id, GIT_TAG, git_rev)

    mpath = run_dir / "metrics.json"
    if mpath.is_file():
        now = int(time.time() * 1000)
        ms = [Metric(k, v, now, 0) for k, v in flatten_metrics(json.loads(mpath.read_text())).items()]
        for i in range(0, len(ms), MAX_METRICS_PER_BATCH):
            client.log_batch(run_id, metrics=ms[i:i + MAX_METRICS_PER_BATCH])
        s["metrics"] = len(ms)
        client.log_artifact(run_id, str(mpath))
        s["artifacts"].append("metrics.json")
    else:
        s["missing"].append("metrics.json")

    if (run_dir / "records").is_dir() and any((run_dir / "records").glob("*.jsonl")):
        from dbfly.evaluation.metrics import load_records

        for split, recs in sorted(load_records(run_dir).items()):
            df = pd.DataFrame([{c: r.get(c) for c in EPISODE_COLUMNS} for r in recs], columns=list(EPISODE_COLUMNS))
            _log_table(client, run_id, df, f"episodes_{split}.json")
            s["tables"].append(f"episodes_{split}.json")
        client.log_artifacts(run_id, str(run_dir / "records"), "records")
        s["artifacts"].append("records")
    else:
        s["missing"].append("records")

    lpath = run_dir / "label_stats.json"
    if lpath.is_file():
        rows = label_stats_rows(json.loads(lpath.read_text()))
        _log_table(client, run_id, pd.DataFrame(rows, columns=["split", "field", "label", "value"]),
                   "label_stats_table.json")
        s["tables"].append("label_stats_table.json")
        client.log_artifact(run_id, str(lpath))
        s["artifacts"].append("label_stats.json")

    rec_root = run_dir / "recordings"
    for split_dir in sorted(p for p in rec_root.iterdir() if p.is_dir()) if rec_root.is_dir() else []:
        files = sorted(split_dir.glob("*.rrd"))
        chosen = files[:max(0, recordings_max)]
        for f in chosen:
            client.log_artifact(run_id, str(f), f"recordings/{split_dir.name}")
        s["recordings"][split_dir.name] = [f.name for f in chosen]
        s["recordings_total"][split_dir.name] = len(files)
    if s["recordings"]:
        client.log_dict(run_id, {k: {"logged": v, "total": s["recordings_total"][k]}
                                 for k, v in s["recordings"].items()}, "recordings.json")
        s["artifacts"] += ["recordings", "recordings.json"]

    for name in ("adapter", "model"):
        d = run_dir / name
        if d.is_dir():
            if dir_max_mb is not None and (mb := _dir_mb(d)) > dir_max_mb:
                s["skipped"].append(f"{name}/ ({mb:.0f} MB > dir_max_mb={dir_max_mb})")
                continue
            client.log_artifacts(run_id, str(d), name)
            s["artifacts"].append(name)
    skipped = len(s["param_conflicts"]) + len(s["params_key_too_long"]) + len(s["skipped"])
    client.set_tag(run_id, "dbfly.log_job.skipped", str(skipped))
    return s


# ------------------------------------------------------------------------- Lightning
@functools.cache
def _attached_logger_cls():
    from lightning.pytorch.loggers import MLFlowLogger

    class AttachedMLFlowLogger(MLFlowLogger):
        """MLFlowLogger on an existing run that leaves the run open when training ends
        (evaluation completes it later); a failed fit still marks it FAILED."""

        def finalize(self, status: str = "success") -> None:
            if status == "failed":
                super().finalize(status)
            elif self._initialized and self._checkpoint_callback:
                self._scan_and_log_checkpoints(self._checkpoint_callback)

    AttachedMLFlowLogger.__module__ = __name__  # picklable through the module's __getattr__
    AttachedMLFlowLogger.__qualname__ = "AttachedMLFlowLogger"
    return AttachedMLFlowLogger


def __getattr__(name):
    if name == "AttachedMLFlowLogger":
        return _attached_logger_cls()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def lightning_logger(uri: str, run_id: str, **kw):
    """Lightning ``MLFlowLogger`` writing into the existing run ``run_id`` (``kw``: e.g.
    ``prefix``, ``log_model``). Note: its first use calls ``mlflow.set_tracking_uri(uri)``."""
    open_store(uri)
    return _attached_logger_cls()(tracking_uri=uri, run_id=run_id, **kw)


# ------------------------------------------------------------------------- reading
def read_sweep(uri: str, parent_run_id: str):
    """One row per run nested under ``parent_run_id``, oldest first: run_id, run_name,
    status, start_time, variant (param ``variant.name``), seed (param ``seed``), then
    ``params.<key>`` and ``metrics.<key>`` columns (as ``mlflow.search_runs`` names them)."""
    import pandas as pd

    client = Client(uri)
    exp_id = client.get_run(parent_run_id).info.experiment_id
    runs, token = [], None
    while True:
        page = client.search_runs([exp_id], f"tags.{PARENT_TAG} = '{parent_run_id}'", max_results=1000,
                                  order_by=["attributes.start_time ASC"], page_token=token)
        runs += list(page)
        token = page.token
        if not token:
            break
    rows = []
    for r in runs:
        p = r.data.params
        rows.append({"run_id": r.info.run_id, "run_name": r.info.run_name, "status": r.info.status,
                     "start_time": pd.to_datetime(r.info.start_time, unit="ms"),
                     "variant": p.get("variant.name"), "seed": p.get("seed"),
                     **{f"params.{k}": v for k, v in p.items()},
                     **{f"metrics.{k}": v for k, v in r.data.metrics.items()}})
    base = ["run_id", "run_name", "status", "start_time", "variant", "seed"]
    return pd.DataFrame(rows, columns=None if rows else base)
