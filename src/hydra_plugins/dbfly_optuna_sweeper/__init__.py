"""dbfly's Optuna sweeper for Hydra (`hydra/sweeper=dbfly_optuna`) and its job-side API.

Inside a job launched by the sweeper::

    from hydra_plugins.dbfly_optuna_sweeper import report, should_prune, pruned_result
    for epoch in range(n):
        ...
        report(epoch, val_sr)
        if should_prune():
            return pruned_result(val_SR=val_sr)   # the sweeper tells Optuna PRUNED
    return {"val_SR": val_sr}

Outside a sweep (the DBFLY_OPTUNA_* env vars unset) report() does nothing and
should_prune() is False, so the same training code runs unchanged.
"""

from hydra_plugins.dbfly_optuna_sweeper.dbfly_optuna_sweeper import (
    ENV_PRUNER,
    ENV_STORAGE,
    ENV_STUDY,
    ENV_TRIAL,
    DBFlyOptunaSweeper,
    DBFlyOptunaSweeperConf,
    PrunerConf,
    current_trial,
    parse_search_space,
    pruned_result,
    report,
    should_prune,
)

__all__ = [
    "ENV_PRUNER",
    "ENV_STORAGE",
    "ENV_STUDY",
    "ENV_TRIAL",
    "DBFlyOptunaSweeper",
    "DBFlyOptunaSweeperConf",
    "PrunerConf",
    "current_trial",
    "parse_search_space",
    "pruned_result",
    "report",
    "should_prune",
]
