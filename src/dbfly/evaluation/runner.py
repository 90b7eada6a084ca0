"""Evaluate a policy on benchmark splits: rollouts, records, metrics, Rerun recordings."""
from __future__ import annotations

import logging
from collections import Counter
from pathlib import Path
from typing import Callable, Sequence

from ..data.spawnarea import DEFAULT_MAX_TARGET_MATCH_M
from ..data.uav_vln_fov import load_episodes
from .metrics import format_table, load_records, metrics_by_split, write_metrics
from .records import EpisodeResult, RecordWriter, records_path, should_record
from .rollout import EvalSettings, RolloutEngine, shard
from .run_guard import RunLock, check_fingerprint, lock_name

log = logging.getLogger("dbfly.eval")


def make_recorder(run_dir: Path, rerun: str, write_recording: Callable | None) -> Callable | None:
    """A recording per selected episode (eval.rerun), into <run dir>/recordings/<split>/<id>.rrd, by
    `write_recording` (tracking.rerun_log.record_episode, handed down: evaluation sits below tracking)."""
    should_record(rerun, 0, True)  # validates the selector before any episode is flown
    if rerun == "none" or write_recording is None:
        return None

    def recorder(record: EpisodeResult, slot) -> None:
        if not should_record(rerun, record.index, record.success):
            return
        world = getattr(slot.sim, "world", None)
        path = run_dir / "recordings" / record.split / f"{record.id}.rrd"
        write_recording(path, record, world=world, frames=slot.frames or None,
                        expert_positions=slot.episode.positions, instruction=slot.episode.raw_instruction)

    return recorder


def load_splits(data_root, splits: Sequence[str], skip_invalid: bool, meta_dir, only_ids: dict | None,
                max_target_match_m: float | None = DEFAULT_MAX_TARGET_MATCH_M) -> dict:
    """Every split's episodes, loaded (and any missing split reported) before an episode flies;
    each skipped episode is named (reason, file) in the log, not only counted in metrics.json."""
    out = {}
    for split in splits:
        eps = load_episodes(data_root, split, skip_invalid=skip_invalid, meta_dir=meta_dir,
                            max_target_match_m=max_target_match_m)
        if eps.report.total_skipped:
            log.warning("split %s: %s", split, eps.report.summary())
        if only_ids and split in only_ids:
            kept = type(eps)(e for e in eps if e.id in only_ids[split])
            kept.report = eps.report
            eps = kept
        out[split] = eps
    return out


def missing_recordings(run_dir: Path, rerun: str) -> list[str]:
    """split/id of every finished episode the selector asks to record whose .rrd is absent
    (a failed write, or a run killed between its record and its recording)."""
    if rerun == "none":
        return []
    recs = load_records(run_dir)
    return sorted(f"{r['split']}/{r['id']}" for rs in recs.values() for r in rs
                  if should_record(rerun, int(r.get("index", 0)), bool(r.get("success")))
                  and not (run_dir / "recordings" / r["split"] / f"{r['id']}.rrd").exists())


def evaluate(policy, make_sim: Callable[[], object], data_root: str | Path, splits: Sequence[str], run_dir: str | Path,
             settings: EvalSettings, thresholds="paper", skip_invalid: bool = False, meta_dir=None,
             progress: bool = True, protocol: str = "dbfly", n_boot: int = 2000, seed: int = 0,
             only_ids: dict | None = None, fingerprint: dict | None = None, resume: str = "strict",
             max_target_match_m: float | None = DEFAULT_MAX_TARGET_MATCH_M, write_recording: Callable | None = None) -> dict:
    """Run every split (resuming finished episodes), then compute metrics from all records.

    The run directory is locked for the whole run (a second evaluator into it is refused, naming
    the holder's pid). ``fingerprint`` (what decides the results) is stored with the records; a
    resume under a different one is refused unless ``resume='force'``. ``only_ids`` ({split: ids})
    restricts a split to some episodes (e.g. the held-out validation episodes of train).
    ``write_recording(path, record, **views)`` writes an episode's recording (none without it)."""
    run_dir = Path(run_dir)
    episodes = load_splits(data_root, splits, skip_invalid, meta_dir, only_ids, max_target_match_m)
    with RunLock(run_dir, lock_name(settings.num_shards, settings.shard_index)):
        forced = check_fingerprint(run_dir, fingerprint, resume) if fingerprint is not None else []
        if forced:
            log.warning("resuming %s under other settings (eval.resume=force): %s", run_dir, "; ".join(forced))
        recorder = make_recorder(run_dir, settings.rerun, write_recording)
        engine = RolloutEngine(policy, make_sim, settings, thresholds, recorder)
        repaired = 0
        close_problems: list = []
        try:
            for split, eps in episodes.items():
                todo = shard(eps, settings.num_shards, settings.shard_index)
                with RecordWriter(records_path(run_dir, split, settings.num_shards, settings.shard_index)) as writer:
                    repaired += writer.repaired_tail
                    n_done = sum(1 for _, e in todo if e.id in writer.done)
                    bar = None
                    if progress:
                        from tqdm import tqdm

                        bar = tqdm(total=len(todo), initial=n_done, desc=f"{policy.name} {split}", unit="ep")
                    engine.run(todo, writer, bar)
                    if bar is not None:
                        bar.close()
        finally:
            if hasattr(make_sim, "close"):  # e.g. the AirSim pool closes the scenes its scene server opened
                close_problems = list(make_sim.close() or [])
        metrics = metrics_from_run(run_dir, protocol, n_boot, seed)
        missing = missing_recordings(run_dir, settings.rerun if write_recording is not None else "none")
        if missing:
            log.warning("%d selected episode(s) have no recording: %s", len(missing), ", ".join(missing[:10]))
        load_skipped: Counter = Counter()
        for eps in episodes.values():
            load_skipped.update(eps.report.skipped)
        for v in metrics.values():
            v["load_skipped"] = dict(load_skipped)
            v["load_skipped_files"] = [m for eps in episodes.values() for m in eps.report.messages]
            v["records_tail_repaired"] = repaired
            v["recordings_failed"] = [f"{s}/{i}: {err}" for s, i, err in engine.recording_failures]
            v["recordings_missing"] = missing
            if forced:
                v["resumed_with_other_settings"] = forced
            if close_problems:
                v["sim_close_problems"] = close_problems
        write_metrics(run_dir, metrics)
    return metrics


def metrics_from_run(run_dir: str | Path, protocol: str = "dbfly", n_boot: int = 2000, seed: int = 0) -> dict:
    """Metrics of every record under <run dir>/records (shards merged)."""
    return metrics_by_split(load_records(run_dir), protocol=protocol, ci=True, n_boot=n_boot, seed=seed)


def print_table(metrics: dict) -> str:
    table = format_table(metrics)
    print(table)
    return table
