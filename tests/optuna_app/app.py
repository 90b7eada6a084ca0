"""A tiny Hydra app for the dbfly_optuna sweeper tests: a known objective of (x, n, mode).

objective = -(x - 2)^2 - (n - 8)^2 / 16 + (0.5 if mode == "release" else 0)
Trial numbers come from DBFLY_OPTUNA_TRIAL; `fail_trial` raises in that trial, `bad_trial`
reports a terrible intermediate value so that the median pruner stops it.
"""

import os

import hydra
from omegaconf import DictConfig

from hydra_plugins.dbfly_optuna_sweeper import pruned_result, report, should_prune


def objective(x: float, n: int, mode: str) -> float:
    return -((x - 2.0) ** 2) - (n - 8) ** 2 / 16.0 + (0.5 if mode == "release" else 0.0)


@hydra.main(version_base="1.3", config_path="conf", config_name="config")
def main(cfg: DictConfig):
    trial = int(os.environ.get("DBFLY_OPTUNA_TRIAL", "-1"))
    if trial == cfg.fail_trial:
        raise RuntimeError(f"trial {trial} fails on purpose")
    value = objective(cfg.x, cfg.n, cfg.mode)
    for step in range(3):
        report(step, -1e9 if trial == cfg.bad_trial else value)
        if should_prune():
            return pruned_result(step=step)
    if cfg.as_dict:
        return {"val_SR": value, "other": 0.0}
    return value


if __name__ == "__main__":
    main()
