"""`dbfly-eval`: evaluate a policy closed-loop on benchmark splits.

    dbfly-eval policy=expert data.root=DIR                 # test, unobject, unscene
    dbfly-eval policy=random data.root=DIR data.split=test eval.batch_size=1
    dbfly-eval policy=fixed stop=detector data.root=DIR eval.rerun=failures
    dbfly-eval policy=expert data.root=DIR eval.num_shards=4 eval.shard_index=2 hydra.run.dir=RUN
    dbfly-eval metrics hydra.run.dir=RUN                    # merge shards / recompute metrics
    dbfly-eval compare +a=RUN_A +b=RUN_B                    # paired SR/SPL difference on the same episodes
    dbfly-eval behaviour +runs=[RUN,...]                    # prior copied, direction right where the prior is wrong
    dbfly-eval reevaluate +run=RUN data.root=DIR             # a trained job's weights on another benchmark
    dbfly-eval grounding +bases=[BASE_A,BASE_B]              # two pretrained bases on every held-out question, paired
"""
from __future__ import annotations

import sys
from pathlib import Path

from omegaconf import DictConfig, OmegaConf

from .common import check_recipe_model, run_dir, run_hydra, split_command, write_json


def write_policy_stats(policy, out) -> None:
    """The policy's own counters (a remote policy's retries, reconnects and timeouts; an OpenAI policy's
    failed requests; a VLM's tokens) into policy_stats.json, and one line on the console."""
    stats = getattr(policy, "stats", None) or getattr(getattr(policy, "policy", None), "stats", None)
    if stats:
        write_json(out / "policy_stats.json", dict(stats))
        print("policy counters: " + ", ".join(f"{k}={v:.4g}" if isinstance(v, float) else f"{k}={v}"
                                               for k, v in sorted(stats.items())))


def eval_job_name(cfg: DictConfig) -> str:
    """The MLflow run name of an evaluation: policy (+ variant for a VLM, + stop) and seed."""
    name = cfg.policy.name + (f"-{cfg.variant.name}" if cfg.policy.name == "vlm" else "")
    if cfg.get("stop") is not None:
        name += "+" + cfg.stop._target_.rsplit(".", 1)[-1]
    return f"eval-{name}-seed{cfg.seed}"


def task(cfg: DictConfig):
    from ..evaluation.from_config import build_settings, evaluate_from_config
    from ..evaluation.metrics import write_metrics
    from ..evaluation.runner import metrics_from_run, print_table
    from ..policy.factory import build_policy
    from ..tracking.jobs import JobTracker
    from ..tracking.rerun_log import record_episode

    out = run_dir()
    if cfg.command == "compare":
        return compare(cfg, out)
    if cfg.command == "behaviour":
        return behaviour(cfg, out)
    if cfg.command == "grounding":
        return grounding(cfg, out)
    if cfg.command == "reevaluate":
        from hydra.core.hydra_config import HydraConfig

        from .reevaluate import reevaluate

        metrics = reevaluate(cfg, out, HydraConfig.get().overrides.task)
        print_table(metrics)
        print(f"records, metrics.json and recordings in {out}")
        return metrics
    if cfg.command == "metrics":
        metrics = metrics_from_run(out, cfg.eval.protocol, int(cfg.eval.n_boot), int(cfg.seed))
        write_metrics(out, metrics)
    else:
        check_recipe_model(cfg, "dbfly-eval")
        build_settings(cfg)  # refused by key before a model loads or a simulator starts
        write_json(out / "config.json", OmegaConf.to_container(cfg, resolve=True))
        tracker = JobTracker.from_config(cfg, out, name=eval_job_name(cfg), app="dbfly-eval")
        try:
            policy = build_policy(cfg)
            metrics = evaluate_from_config(cfg, policy, out, write_recording=record_episode)
            write_policy_stats(policy, out)
            tracker.finish(ok=True)
        except BaseException:
            tracker.finish(ok=False)
            raise
    write_json(out / "config.json", OmegaConf.to_container(cfg, resolve=True))
    print(f"policy: {cfg.policy.name}" + (f" + stop={cfg.stop._target_.rsplit('.', 1)[-1]}" if cfg.get("stop") else ""))
    print_table(metrics)
    print(f"records, metrics.json and recordings in {out}")
    return metrics


def compare(cfg: DictConfig, out):
    """Paired comparison of two runs (or of two lists of runs, one per seed, paired in order) on
    the same episodes: SR and SPL differences with their intervals, per split and pooled; with several
    runs a row, the seed level too (paired by position, and unpaired). Rows of different sizes get the
    unpaired seed level only."""
    from ..evaluation.compare import as_run_list, compare_runs
    from ..evaluation.seed_level import seed_level_sr, unpaired_sr

    if not cfg.get("a") or not cfg.get("b"):
        sys.exit("dbfly-eval compare: give +a=<run dir> +b=<run dir> (or +a=[runs] +b=[runs], paired by seed)")
    a, b = as_run_list(cfg.a), as_run_list(cfg.b)
    saved = {"a": a[0] if isinstance(cfg.a, str) else a, "b": b[0] if isinstance(cfg.b, str) else b}
    res = None
    if len(a) == len(b):
        try:
            res = compare_runs(a, b, n_boot=int(cfg.eval.n_boot), seed=int(cfg.seed))
        except ValueError as e:
            sys.exit(f"dbfly-eval compare: {e}")
        for split, r in res.items():
            sr = r["SR"]
            print(f"{split:9s} N={sr['N']:4d}  SR a-b = {sr['diff']:+.2f} pp  95% CI [{sr['ci'][0]:+.2f}, "
                  f"{sr['ci'][1]:+.2f}]  only a: {sr['only_a']}  only b: {sr['only_b']}  McNemar p = {sr['p_value']:.3g}")
        saved["splits"] = res
    elif min(len(a), len(b)) < 2:
        sys.exit(f"dbfly-eval compare: a and b have {len(a)} and {len(b)} runs: pair them one per seed (the same "
                 f"number), or give at least 2 runs a row for the unpaired seed level")
    else:
        print(f"a and b have {len(a)} and {len(b)} runs: no pairs, so no pooled or paired test; the unpaired seed "
              f"level only")
    if len(a) > 1 and len(a) == len(b):  # several seeds: each run pair is one unit too (the training seed's variance)
        saved["seed_level"] = lv = seed_level_sr(a, b)
        for split, s in lv.items():
            print(f"{split:9s} seed level, {s['pairs']} pairs: SR a-b per pair "
                  + ", ".join(f"{d:+.1f}" for d in s["diffs"])
                  + f" pp; mean {s['mean']:+.2f}, 95% t-interval [{s['t_interval'][0]:+.2f}, {s['t_interval'][1]:+.2f}]"
                  f"; sign-flip p = {s['sign_flip_p']:.3g} (smallest possible {s['smallest_possible_p']:.3g})")
    if min(len(a), len(b)) > 1 and len(a) + len(b) <= 20:
        try:
            saved["seed_level_unpaired"] = un = unpaired_sr(a, b)
        except (FileNotFoundError, ValueError) as e:
            sys.exit(f"dbfly-eval compare: {e}")
        for split, s in un.items():
            print(f"{split:9s} unpaired, {s['runs_a']} vs {s['runs_b']} runs: SR {s['mean_a']:.2f} vs {s['mean_b']:.2f}"
                  f", a-b {s['diff']:+.2f} pp, 95% Welch t-interval [{s['t_interval'][0]:+.2f}, "
                  f"{s['t_interval'][1]:+.2f}]; permutation p = {s['permutation_p']:.3g} (of {s['assignments']})")
    elif min(len(a), len(b)) > 1:
        print(f"unpaired seed level left out: {len(a)} + {len(b)} runs, more than the exact test's 20")
    write_json(out / "comparison.json", saved)
    return res


def behaviour(cfg: DictConfig, out):
    """Per run and split, from the records: the prior copied into target_direction, the direction right
    where the prior is wrong, stops near the target, how near the failed episodes came, what the
    collisions hit and where the wrong stops were (dbfly.evaluation.behaviour)."""
    from ..evaluation.behaviour import behaviour as behaviour_of
    from ..evaluation.compare import as_run_list
    from ..evaluation.metrics import load_records

    if not cfg.get("runs"):
        sys.exit("dbfly-eval behaviour: give +runs=[<run dir>, ...]")
    near = float(cfg.get("near_m", 10.0))
    res = {}
    for run in as_run_list(cfg.runs):
        try:
            recs = load_records(run)
        except (FileNotFoundError, ValueError) as e:
            sys.exit(f"dbfly-eval behaviour: {e}")
        res[run] = {split: behaviour_of(rs, near_m=near) for split, rs in sorted(recs.items())}
        for split, b in res[run].items():
            print(f"{run} {split:9s} decisions {b['decisions']:4d}  prior copied {b['prior_copied']:.0%}  "
                  f"right where the prior is wrong {b['right_where_prior_wrong']:.0%} (of {b['prior_wrong_decisions']})  "
                  f"stops within {near:g} m {b['stops_near']} of {b['stops']}"
                  + (f"  without a direction {b['without_direction']}" if b["without_direction"] else ""))
            a = b["approach"]
            print(f"{'':{len(run)}} {'':9s} approach: success {a['success']}  near missed {a['near_missed']}  "
                  f"passed above {a['passed_above']} (median {b['passed_above_median_height']:.1f} m high)  "
                  f"never near {a['never_near']}")
            c = b["collisions"]
            print(f"{'':{len(run)}} {'':9s} collisions: " + "  ".join(f"{k} {v}" for k, v in c.items())
                  + f"  wrong stops {b['wrong_stops']} (median {b['wrong_stop_median_horizontal']:.1f} m away, "
                  f"{b['wrong_stop_median_height']:.1f} m high; the target "
                  + ", ".join(f"{k} {v}" for k, v in b["wrong_stop_sides"].items()) + ")")
    write_json(out / "behaviour.json", res)
    return res


def grounding(cfg: DictConfig, out):
    """Held-out grounding of one pretrained tiny base, or of two paired by question (first minus second), on
    every question of the held-out worlds (dbfly.evaluation.base_grounding)."""
    from ..evaluation.base_grounding import compare_bases
    from ..evaluation.compare import as_run_list

    if not cfg.get("bases"):
        sys.exit("dbfly-eval grounding: give +bases=[<base dir>] or +bases=[<base dir>,<base dir>] (a - b)")
    try:
        res = compare_bases(as_run_list(cfg.bases), n_boot=int(cfg.eval.n_boot), seed=int(cfg.seed))
    except ValueError as e:
        sys.exit(f"dbfly-eval grounding: {e}")
    names = [Path(b).name for b in res["bases"]]
    print(f"{res['questions']} held-out questions; exact match % [95% CI]")
    print("| kind | most common answer | " + " | ".join(names) + (" | a - b (McNemar p) |" if len(names) == 2 else " |"))
    def row(part: dict, k: str) -> dict:  # a kind's entry, or the one over all questions
        return part["all"] if k == "all" else part["by_kind"][k]

    for k in list(res["majority_answer"]) + ["all"]:
        cells = [f"{r['accuracy']:.1f} [{r['ci'][0]:.1f}, {r['ci'][1]:.1f}]"
                 for r in (row(res["per_base"][b], k) for b in res["bases"])]
        maj = "" if k == "all" else f"{res['majority_answer'][k]:.1f}"
        line = f"| {k} | {maj} | " + " | ".join(cells)
        if "paired" in res:
            p = row(res["paired"], k)
            line += f" | {p['diff']:+.1f} [{p['ci'][0]:+.1f}, {p['ci'][1]:+.1f}] ({p['p_value']:.2g})"
        print(line + " |")
    write_json(out / "grounding.json", res)
    return res


COMMANDS = ("evaluate", "metrics", "compare", "behaviour", "reevaluate", "grounding")


def main() -> None:
    cmd, args = split_command(sys.argv, COMMANDS, "dbfly-eval", default="evaluate")
    run_hydra(task, args, "dbfly-eval", [f"command={cmd}"], config_name="eval_app")


if __name__ == "__main__":
    main()
