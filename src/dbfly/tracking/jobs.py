"""One MLflow run per job (training + evaluation), nested under the sweep's parent run."""
from __future__ import annotations

import logging
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

log = logging.getLogger("dbfly.tracking")
PARENT_ENV = "DBFLY_MLFLOW_PARENT_RUN_ID"


def sweep_dir() -> Path | None:
    """The multirun sweep directory when this job is part of one."""
    try:
        from hydra.core.hydra_config import HydraConfig
        from hydra.types import RunMode

        hc = HydraConfig.get()
        return Path(hc.sweep.dir) if hc.mode == RunMode.MULTIRUN else None
    except (ValueError, ImportError):
        return None


class JobTracker:
    def __init__(self, cfg: DictConfig | None, out: Path, name: str | None = None, app: str = "dbfly-train"):
        self.cfg, self.out, self.run_id, self.uri = cfg, out, None, None
        if cfg is None:
            return
        import os

        from . import mlflow_log as ml

        t = cfg.tracking
        self.uri = ml.tracking_uri(t.uri, t.log_dir)
        sweep = sweep_dir()
        parent = os.environ.get(PARENT_ENV) or (ml.read_parent_marker(sweep) if sweep else None)
        if sweep and not parent:  # Hydra turns a failing callback into a warning: say what it costs
            log.warning("multirun job without an MLflow parent run (no %s/%s): the sweep's runs are not grouped; "
                        "see Hydra's SweepCallback warning above", sweep, ml.PARENT_MARKER)
        name = cfg.get("job_name") or name or f"{cfg.variant.name}-seed{cfg.seed}"
        # start_job_run / create_parent_run take the experiment's name, not its id
        self.run_id = ml.start_job_run(self.uri, str(t.experiment), str(name), parent_run_id=parent,
                                       tags={"dbfly.job": str(name), "dbfly.run_dir": str(out), "dbfly.app": app})
        log.info("MLflow run %s (parent %s) at %s", self.run_id, parent, self.uri)

    @classmethod
    def from_config(cls, cfg: DictConfig, out: Path, name: str | None = None, app: str = "dbfly-train") -> "JobTracker":
        return cls(cfg if cfg.get("tracking") is not None and cfg.tracking.enabled else None, out, name, app)

    def lightning_logger(self):
        if self.run_id is None:
            return None
        from .mlflow_log import lightning_logger

        return lightning_logger(self.uri, self.run_id)

    def finish(self, ok: bool) -> None:
        if self.run_id is None:
            return
        from . import mlflow_log as ml
        from ..variants import variant_from_config

        cfg = self.cfg
        flags = {k: (list(v) if isinstance(v, tuple) else v) for k, v in vars(variant_from_config(cfg.variant)).items()}
        try:
            ml.log_job(self.uri, self.run_id, self.out, OmegaConf.to_container(cfg, resolve=True), variant_flags=flags,
                       git_rev=ml.git_revision(Path(__file__).resolve().parents[3]),
                       recordings_max=int(cfg.tracking.recordings_max))
        finally:
            ml.finish_run(self.uri, self.run_id, "FINISHED" if ok else "FAILED")


try:
    from hydra.experimental.callback import Callback as _HydraCallback
except ImportError:  # pragma: no cover
    _HydraCallback = object


class SweepCallback(_HydraCallback):
    """Hydra callback: the parent run of a multirun sweep, created before any job starts.

    The parent ends FINISHED after the last job. A sweep that stops before (a job raised, Ctrl-C) ends it
    FAILED when the process exits, one killed by SIGTERM ends it KILLED, so that no parent stays RUNNING."""

    def on_multirun_start(self, config: DictConfig, **kwargs) -> None:
        if config.get("tracking") is None or not config.tracking.enabled:
            return
        from hydra.conf import HydraConf
        from hydra.core.hydra_config import HydraConfig
        from omegaconf import OmegaConf

        from . import mlflow_log as ml

        # before the first job Hydra has not set its config, and paths.* resolve ${hydra:runtime.cwd}
        if not HydraConfig.initialized() and OmegaConf.get_type(config, "hydra") is HydraConf:
            HydraConfig.instance().set_config(config)
        t = config.tracking
        uri = ml.tracking_uri(t.uri, t.log_dir)
        sweep = Path(config.hydra.sweep.dir)
        name = config.get("study") or sweep.name
        run_id = ml.create_parent_run(uri, str(t.experiment), str(name), tags={"dbfly.sweep_dir": str(sweep)})
        ml.write_parent_marker(sweep, run_id)
        self._parent = (uri, run_id)
        log.info("MLflow parent run %s for sweep %s", run_id, sweep)
        self._close_if_stopped()

    def _close_if_stopped(self) -> None:
        import atexit
        import os
        import signal

        # a forked child (a prefetch worker, which Pool.terminate() ends by SIGTERM) inherits the handler and the
        # atexit hook: only the sweep's own process may end the parent run
        self._pid = os.getpid()
        atexit.register(self._end, "FAILED")
        if signal.getsignal(signal.SIGTERM) is signal.SIG_DFL:  # never replace a handler someone else set
            def on_term(signum, frame):
                if os.getpid() == self._pid:
                    self._end("KILLED")
                signal.signal(signal.SIGTERM, signal.SIG_DFL)
                os.kill(os.getpid(), signal.SIGTERM)
            signal.signal(signal.SIGTERM, on_term)

    def _end(self, status: str) -> None:
        import os

        if getattr(self, "_pid", os.getpid()) != os.getpid():
            return  # a forked child's exit: the sweep goes on in its own process
        parent, self._parent = getattr(self, "_parent", None), None
        if parent is None:
            return
        from . import mlflow_log as ml

        try:
            ml.finish_run(parent[0], parent[1], status)
            if status != "FINISHED":
                log.warning("MLflow parent run %s ended %s: the sweep stopped before its last job", parent[1], status)
        except Exception as e:  # noqa: BLE001 - at exit: say it, do not mask the sweep's own error
            if status == "FINISHED":
                raise
            log.warning("could not end MLflow parent run %s as %s: %s", parent[1], status, e)

    def on_multirun_end(self, config: DictConfig, **kwargs) -> None:
        self._end("FINISHED")


def log_report(uri: str, run_id: str, report_dir: Path) -> None:
    """The report's files (tables, plots) as artifacts of the sweep's parent run."""
    from mlflow import MlflowClient

    MlflowClient(uri).log_artifacts(run_id, str(report_dir), artifact_path="report")
