"""A Hydra sweeper on Optuna's ask-and-tell interface (`hydra/sweeper=dbfly_optuna`).

Each batch asks `n_jobs` trials, launches them together through the configured Hydra
launcher, and tells every trial its outcome:

- COMPLETE with the job's return value: a number, or `ret[metric]` for a dict;
- PRUNED when the job returned a dict with `pruned: true` or raised `optuna.TrialPruned`;
- FAIL when the job raised, returned None/NaN, a non-number, or a dict without `metric`.

Search space (`hydra.sweeper.params`, override key -> spec string):

    float(low, high)  float(low, high, log=true)  float(low, high, step=0.1)
    int(low, high)    int(low, high, step=4)      int(low, high, log=true)
    choice(v1, v2, ...)   values: ints, floats, true/false, null, bare or quoted strings

On the command line quote the spec, Hydra's grammar has its own float()/int()/choice():
`'+hydra.sweeper.params.lr="float(1e-5, 1e-3, log=true)"'` (`+` for a key new to params).

Command-line overrides that are not sweeps (`key=value`) are fixed for every trial; sweep
overrides (`key=a,b`, `choice(...)`, `range(...)`) are rejected: put them in `params`.

The study lives in `storage` (`sqlite:///file.db`, any SQLAlchemy URL, or
`journal:///file.log` for Optuna's JournalStorage, paths as for sqlite: 3 slashes then a
relative path, 4 for an absolute one; default `sqlite:///<sweep dir>/optuna.db`).
Re-running with the same storage and `study_name` resumes: finished trials (COMPLETE,
PRUNED, FAIL) count toward `n_trials`; RUNNING ones (another worker's, or left by a killed
sweep) are logged and not counted. With a `seed`, run k of a study seeds its sampler with
seed + (trials already in the study), so a resumed run does not replay earlier params. Each job gets the env vars DBFLY_OPTUNA_STORAGE,
DBFLY_OPTUNA_STUDY, DBFLY_OPTUNA_TRIAL, DBFLY_OPTUNA_PRUNER (through `hydra.job.env_set`,
so any launcher carries them); `report(step, value)` and `should_prune()` use them.
Results go to `<sweep dir>/optuna_results.yaml` after every batch.
"""

# no `from __future__ import annotations`: Hydra's plugin scan executes this module before it
# is in sys.modules, where dataclasses cannot resolve string annotations.
import json
import logging
import math
import re
import traceback
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any, Dict, List, Mapping, Optional, Sequence

from hydra.core.config_store import ConfigStore
from hydra.core.override_parser.overrides_parser import OverridesParser
from hydra.core.utils import JobReturn, JobStatus
from hydra.errors import HydraException
from hydra.plugins.sweeper import Sweeper
from hydra.types import HydraContext, TaskFunction
from omegaconf import DictConfig, OmegaConf

from hydra_plugins.dbfly_optuna_sweeper import (
    ENV_PRUNER,
    ENV_STORAGE,
    ENV_STUDY,
    ENV_TRIAL,
    make_pruner,
    open_storage,
)

# optuna is imported lazily: Hydra's plugin scan imports this module in every Hydra app.

log = logging.getLogger(__name__)

RESULTS_FILE = "optuna_results.yaml"


@dataclass
class PrunerConf:
    name: str = "none"  # none | median
    n_startup_trials: int = 5  # median: no pruning until this many trials completed
    n_warmup_steps: int = 0  # median: no pruning before this step
    interval_steps: int = 1


@dataclass
class DBFlyOptunaSweeperConf:
    _target_: str = "hydra_plugins.dbfly_optuna_sweeper.dbfly_optuna_sweeper.DBFlyOptunaSweeper"
    study_name: Optional[str] = None  # null: hydra.job.name
    storage: Optional[str] = None  # null: sqlite:///<sweep dir>/optuna.db
    direction: str = "maximize"  # maximize | minimize
    metric: Optional[str] = None  # key read when a job returns a dict
    n_trials: int = 20  # total in the study, trials of earlier runs included
    n_jobs: int = 1  # trials asked and launched together per batch
    seed: Optional[int] = None
    sampler: str = "tpe"  # tpe | random
    tpe_n_startup_trials: int = 10
    pruner: PrunerConf = field(default_factory=PrunerConf)
    params: Dict[str, str] = field(default_factory=dict)


ConfigStore.instance().store(
    group="hydra/sweeper", name="dbfly_optuna", node=DBFlyOptunaSweeperConf, provider="dbfly"
)


# ---------------------------------------------------------------- search space syntax
_SPEC = re.compile(r"^\s*(float|int|choice)\s*\((.*)\)\s*$", re.S)
_BARE = re.compile(r"^[A-Za-z_][\w\-./]*$")


def _split_args(text: str) -> List[str]:
    out, cur, quote = [], "", None
    for ch in text:
        if quote:
            cur += ch
            quote = None if ch == quote else quote
        elif ch in "'\"":
            cur, quote = cur + ch, ch
        elif ch == ",":
            out.append(cur.strip())
            cur = ""
        else:
            cur += ch
    if quote:
        raise ValueError(f"unterminated quote in {text!r}")
    if cur.strip() or out:
        out.append(cur.strip())
    if any(a == "" for a in out):
        raise ValueError(f"empty argument in {text!r}")
    return out


def _literal(text: str) -> Any:
    if len(text) >= 2 and text[0] == text[-1] and text[0] in "'\"":
        return text[1:-1]
    low = text.lower()
    if low in ("true", "false"):
        return low == "true"
    if low in ("null", "none"):
        return None
    for conv in (int, float):
        try:
            return conv(text)
        except ValueError:
            pass
    return text


def parse_search_space(key: str, spec: str):
    """One `params` entry -> an Optuna distribution (raises ValueError on bad syntax)."""
    from optuna.distributions import (
        CategoricalDistribution,
        FloatDistribution,
        IntDistribution,
    )

    m = _SPEC.match(str(spec))
    if not m:
        raise ValueError(f"params.{key}: {spec!r} is not float(...), int(...) or choice(...)")
    kind, args = m.group(1), _split_args(m.group(2))
    pos = [_literal(a) for a in args if not re.match(r"^\w+\s*=", a)]
    kw = {k.strip(): _literal(v.strip()) for k, v in (a.split("=", 1) for a in args if re.match(r"^\w+\s*=", a))}
    try:
        if kind == "choice":
            if kw or not pos:
                raise ValueError("choice takes one or more values and no keywords")
            return CategoricalDistribution(pos)
        if len(pos) != 2 or set(kw) - {"log", "step"}:
            raise ValueError(f"{kind} takes (low, high[, log=..][, step=..])")
        log_, step = bool(kw.get("log", False)), kw.get("step")
        if kind == "int":
            if not all(isinstance(v, int) and not isinstance(v, bool) for v in pos):
                raise ValueError("int bounds must be integers")
            return IntDistribution(pos[0], pos[1], log=log_, step=int(step or 1))
        return FloatDistribution(float(pos[0]), float(pos[1]), log=log_, step=step)
    except (ValueError, TypeError) as e:
        raise ValueError(f"params.{key}: bad search space {spec!r}: {e}") from None


def _fmt_value(v: Any) -> str:
    """A sampled value as a Hydra override value (strings quoted unless plain)."""
    if isinstance(v, bool):
        return "true" if v else "false"
    if v is None:
        return "null"
    if isinstance(v, (int, float)):
        return repr(v)
    s = str(v)
    if _BARE.match(s) and _literal(s) == s:
        return s
    return _quote(s)


def _quote(s: str) -> str:
    if "'" not in s and not s.endswith("\\"):
        return f"'{s}'"
    if '"' not in s and not s.endswith("\\"):
        return f'"{s}"'
    raise HydraException(f"cannot quote {s!r} as a Hydra override value")


# ---------------------------------------------------------------- storage, pruner
def _absolute_storage(url: str) -> str:
    """Relative sqlite/journal paths made absolute (jobs may run in another cwd)."""
    for prefix in ("sqlite:///", "journal:///"):
        if url.startswith(prefix):
            path = Path(url[len(prefix):]).expanduser().absolute()
            path.parent.mkdir(parents=True, exist_ok=True)
            return prefix + str(path)
    return url


def _pruner_spec(conf: Mapping[str, Any]) -> str:
    name = str(conf.get("name", "none")).lower()
    if name in ("none", "nop", "null"):
        return "none"
    if name != "median":
        raise HydraException(f"hydra.sweeper.pruner.name={name!r}: expected none or median")
    keys = ("n_startup_trials", "n_warmup_steps", "interval_steps")
    return "median:" + ":".join(str(int(conf.get(k, d))) for k, d in zip(keys, (5, 0, 1)))


def _redact(url: str) -> str:
    return re.sub(r"://([^:/@]+):[^@/]*@", r"://\1:***@", url)


# ---------------------------------------------------------------- the sweeper
class DBFlyOptunaSweeper(Sweeper):
    def __init__(self, study_name: Optional[str], storage: Optional[str], direction: str,
                 metric: Optional[str], n_trials: int, n_jobs: int, seed: Optional[int],
                 sampler: str, tpe_n_startup_trials: int, pruner: Mapping[str, Any],
                 params: Optional[Mapping[str, str]]) -> None:
        if direction not in ("maximize", "minimize"):
            raise HydraException(f"hydra.sweeper.direction={direction!r}: maximize or minimize")
        if sampler not in ("tpe", "random"):
            raise HydraException(f"hydra.sweeper.sampler={sampler!r}: tpe or random")
        if n_trials < 0 or n_jobs < 1:
            raise HydraException("hydra.sweeper: need n_trials >= 0 and n_jobs >= 1")
        self.study_name, self.storage_url, self.direction = study_name, storage, direction
        self.metric, self.n_trials, self.n_jobs, self.seed = metric, n_trials, n_jobs, seed
        self.sampler_name, self.tpe_n_startup_trials = sampler, tpe_n_startup_trials
        self.pruner_spec = _pruner_spec(pruner or {})
        self.params = dict(params or {})
        try:
            self.distributions = {k.lstrip("+"): parse_search_space(k, v) for k, v in self.params.items()}
        except ValueError as e:
            raise HydraException(str(e)) from None
        self.hydra_context: Optional[HydraContext] = None
        self.config: Optional[DictConfig] = None
        self.launcher = None

    def setup(self, *, hydra_context: HydraContext, task_function: TaskFunction,
              config: DictConfig) -> None:
        from hydra.core.plugins import Plugins

        self.hydra_context, self.config = hydra_context, config
        self.launcher = Plugins.instance().instantiate_launcher(
            hydra_context=hydra_context, task_function=task_function, config=config
        )

    def _fixed_overrides(self, arguments: List[str]) -> List[str]:
        parser = OverridesParser.create(config_loader=self.hydra_context.config_loader)
        fixed = []
        for ov in parser.parse_overrides(arguments):
            key = ov.get_key_element()
            if ov.is_sweep_override():
                raise HydraException(
                    f"dbfly_optuna sweeper: sweep override '{ov.input_line}' is not supported; "
                    f"give a search space in hydra.sweeper.params instead, e.g. "
                    f"hydra.sweeper.params.{key.lstrip('+~')}='choice(a, b)'"
                )
            if key.lstrip("+~") in {k.lstrip("+~") for k in self.params}:
                raise HydraException(f"'{key}' is both a fixed override and in hydra.sweeper.params")
            fixed.append(f"{key}={ov.get_value_element_as_str()}")
        return fixed

    def sweep(self, arguments: List[str]) -> Any:
        import optuna
        from optuna.trial import TrialState

        assert self.config is not None and self.launcher is not None
        fixed = self._fixed_overrides(arguments)
        sweep_dir = Path(self.config.hydra.sweep.dir)
        sweep_dir.mkdir(parents=True, exist_ok=True)
        OmegaConf.save(self.config, sweep_dir / "multirun.yaml")

        url = _absolute_storage(self.storage_url or f"sqlite:///{sweep_dir / 'optuna.db'}")
        name = self.study_name or str(self.config.hydra.job.name)
        storage = open_storage(url)
        study = optuna.create_study(study_name=name, storage=storage,
                                    pruner=make_pruner(self.pruner_spec),
                                    direction=self.direction, load_if_exists=True)
        if study.direction.name.lower() != self.direction:
            raise HydraException(f"study '{name}' exists with direction {study.direction.name.lower()}")
        existing = study.get_trials(deepcopy=False)
        # a fresh seed per resumed run, else the sampler would replay the first trials' params
        seed = None if self.seed is None else self.seed + len(existing)
        study.sampler = (optuna.samplers.RandomSampler(seed=seed) if self.sampler_name == "random"
                         else optuna.samplers.TPESampler(seed=seed, n_startup_trials=self.tpe_n_startup_trials))
        done_states = (TrialState.COMPLETE, TrialState.PRUNED, TrialState.FAIL)
        n_done = sum(t.state in done_states for t in existing)
        n_other = len(existing) - n_done
        log.info(f"Optuna study '{name}' in {_redact(url)}: {n_done} finished trials"
                 + (f", {n_other} running/waiting (not counted)" if n_other else "")
                 + f"; target n_trials={self.n_trials}, batches of {self.n_jobs}")
        env_common = [f"++hydra.job.env_set.{ENV_STORAGE}={_quote(url)}",
                      f"++hydra.job.env_set.{ENV_STUDY}={_quote(name)}",
                      f"++hydra.job.env_set.{ENV_PRUNER}={_quote(self.pruner_spec)}"]
        returns: List[Sequence[JobReturn]] = []
        this_run = {"COMPLETE": 0, "PRUNED": 0, "FAIL": 0}
        while n_done < self.n_trials:
            trials = [study.ask(self.distributions) for _ in range(min(self.n_jobs, self.n_trials - n_done))]
            batch = []
            for t in trials:
                ovs = [f"{k}={_fmt_value(t.params[k.lstrip('+')])}" for k in self.params]
                t.set_user_attr("overrides", ovs)
                batch.append(fixed + ovs + env_common + [f"++hydra.job.env_set.{ENV_TRIAL}={t.number}"])
            try:
                self.validate_batch_is_legal(batch)
                results = self.launcher.launch(batch, initial_job_idx=trials[0].number)
            except BaseException:
                log.error(f"launching trials {[t.number for t in trials]} failed; told FAIL")
                for t in trials:
                    study.tell(t, state=TrialState.FAIL, skip_if_finished=True)
                raise
            for t, r in zip(trials, results):
                state, value, error = self._outcome(r)
                out_dir = OmegaConf.select(r.hydra_cfg, "hydra.runtime.output_dir") if r.hydra_cfg else None
                if out_dir:
                    t.set_user_attr("job_dir", str(out_dir))
                if error:
                    t.set_user_attr("error", error)
                    log.error(f"trial {t.number} ({t.user_attrs['overrides']}) FAIL: {error}")
                study.tell(t, value, state=state, skip_if_finished=True)
                this_run[state.name] += 1
            n_done += len(trials)
            returns.append(results)
            self._write_results(study, sweep_dir / RESULTS_FILE, url, this_run)
        if not returns:  # nothing launched: still write the summary
            self._write_results(study, sweep_dir / RESULTS_FILE, url, this_run)
        return returns

    def _outcome(self, r: JobReturn):
        """(TrialState, value or None, error text or None) of one job."""
        from optuna import TrialPruned
        from optuna.trial import TrialState

        if r.status != JobStatus.COMPLETED:
            exc = r._return_value
            if isinstance(exc, TrialPruned):
                return TrialState.PRUNED, None, None
            tb = "".join(traceback.format_exception(exc)) if isinstance(exc, BaseException) else ""
            if tb:
                log.error(tb)
            return TrialState.FAIL, None, f"raised {exc!r}"
        ret = r._return_value
        if isinstance(ret, Mapping) or OmegaConf.is_dict(ret):
            if ret.get("pruned"):
                return TrialState.PRUNED, None, None
            if self.metric is None:
                return TrialState.FAIL, None, "job returned a dict; set hydra.sweeper.metric"
            if self.metric not in ret:
                return TrialState.FAIL, None, f"metric '{self.metric}' not in returned keys {list(ret)}"
            ret = ret[self.metric]
        try:
            value = float(ret)
        except (TypeError, ValueError):
            return TrialState.FAIL, None, f"returned {ret!r}, not a number"
        if math.isnan(value):
            return TrialState.FAIL, None, "returned NaN"
        return TrialState.COMPLETE, value, None

    def _write_results(self, study, path: Path, url: str, this_run: Dict[str, int]) -> None:
        from optuna.trial import TrialState

        trials = study.get_trials(deepcopy=False)
        counts: Dict[str, int] = {}
        for t in trials:
            counts[t.state.name] = counts.get(t.state.name, 0) + 1
        complete = [t for t in trials if t.state == TrialState.COMPLETE]
        best = None
        if complete:
            b = study.best_trial
            best = {"number": b.number, "value": b.value, "params": dict(b.params),
                    "overrides": b.user_attrs.get("overrides", []),
                    "job_dir": b.user_attrs.get("job_dir")}
        table = []
        for t in trials:
            row = {"number": t.number, "state": t.state.name, "value": t.value,
                   "params": dict(t.params), "job_dir": t.user_attrs.get("job_dir")}
            if t.intermediate_values:
                row["last_step"] = max(t.intermediate_values)
            if "error" in t.user_attrs:
                row["error"] = t.user_attrs["error"]
            table.append(row)
        doc = {"study_name": study.study_name, "storage": _redact(url),
               "direction": self.direction, "metric": self.metric, "n_trials": self.n_trials,
               "counts": counts, "this_run": this_run, "best": best,
               "params": self.params, "trials": table}
        OmegaConf.save(OmegaConf.create(json.loads(json.dumps(doc, default=str))), path)
        log.info(f"Optuna: {counts} (this run {this_run}); best "
                 + (f"#{best['number']} value={best['value']} {best['params']}" if best else "none")
                 + f"; table in {path}")
