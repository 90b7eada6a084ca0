"""dbfly's Optuna sweeper for Hydra (`hydra/sweeper=dbfly_optuna`): the job-side API.

The sweeper and its config schema are in `.dbfly_optuna_sweeper`. The sweeper sets these
env vars in every job (via `hydra.job.env_set`): DBFLY_OPTUNA_STORAGE (storage URL),
DBFLY_OPTUNA_STUDY (study name), DBFLY_OPTUNA_TRIAL (trial number), DBFLY_OPTUNA_PRUNER
(`none` or `median:<n_startup_trials>:<n_warmup_steps>:<interval_steps>`).

Inside a job launched by the sweeper::

    from hydra_plugins.dbfly_optuna_sweeper import report, should_prune, pruned_result
    for epoch in range(n):
        ...
        report(epoch, val_sr)
        if should_prune():
            return pruned_result(val_SR=val_sr)   # the sweeper tells Optuna PRUNED
    return {"val_SR": val_sr}                     # read through hydra.sweeper.metric=val_SR

Raising `optuna.TrialPruned` instead of returning also gives PRUNED. Outside a sweep (the
env vars unset) report() does nothing and should_prune() is False, so the same training
code runs unchanged.
"""

from __future__ import annotations

import os
from typing import Any, Dict

# optuna is imported lazily: Hydra's plugin scan imports this package in every Hydra app.

ENV_STORAGE = "DBFLY_OPTUNA_STORAGE"
ENV_STUDY = "DBFLY_OPTUNA_STUDY"
ENV_TRIAL = "DBFLY_OPTUNA_TRIAL"
ENV_PRUNER = "DBFLY_OPTUNA_PRUNER"

__all__ = ["ENV_PRUNER", "ENV_STORAGE", "ENV_STUDY", "ENV_TRIAL", "current_trial", "make_pruner",
           "open_storage", "pruned_result", "report", "should_prune"]


def open_storage(url: str):
    """An Optuna storage: `journal:///<path>` -> JournalStorage on a file (the path after the
    third slash, as for sqlite: `journal:///rel.log`, `journal:////abs/x.log`), else an RDB
    (SQLAlchemy) URL such as `sqlite:///optuna.db` or `postgresql://host/db`."""
    import optuna

    if url.startswith("journal:///"):
        from optuna.storages.journal import JournalFileBackend, JournalStorage

        return JournalStorage(JournalFileBackend(url[len("journal:///"):]))
    return optuna.storages.RDBStorage(url)


def make_pruner(spec: str):
    """'none' or 'median:<n_startup_trials>:<n_warmup_steps>:<interval_steps>'."""
    import optuna

    if spec in ("", "none"):
        return optuna.pruners.NopPruner()
    _, a, b, c = spec.split(":")
    return optuna.pruners.MedianPruner(int(a), int(b), int(c))


_current: Dict[tuple, Any] = {}


def current_trial():
    """The running trial of this job (an `optuna.Trial`), or None outside a dbfly_optuna sweep."""
    key = tuple(os.environ.get(k) for k in (ENV_STORAGE, ENV_STUDY, ENV_TRIAL, ENV_PRUNER))
    if not all(key[:3]):
        return None
    if key not in _current:
        import optuna

        study = optuna.load_study(
            study_name=key[1], storage=open_storage(key[0]), pruner=make_pruner(key[3] or "none")
        )
        tid = study._storage.get_trial_id_from_study_id_trial_number(study._study_id, int(key[2]))
        _current.clear()
        _current[key] = optuna.Trial(study, tid)
    return _current[key]


def report(step: int, value: float) -> None:
    """Report an intermediate value of the running trial (no-op outside a sweep)."""
    trial = current_trial()
    if trial is not None:
        trial.report(float(value), int(step))


def should_prune() -> bool:
    """Whether the pruner stops the running trial now (False outside a sweep); when True,
    return `pruned_result()` (or a dict with `pruned: True`) or raise optuna.TrialPruned."""
    trial = current_trial()
    return bool(trial is not None and trial.should_prune())


def pruned_result(**extra: Any) -> Dict[str, Any]:
    return {"pruned": True, **extra}
