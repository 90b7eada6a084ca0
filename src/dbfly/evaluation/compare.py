"""Paired comparison of two sets of runs (e.g. a variant and `full`, one run per seed).

Runs are paired in the order given (a[k] with b[k], the same seed); every episode of every pair
is one paired unit, so SR differences pool over seeds. Each split is compared on its own, and
the evaluation splits present in both are also pooled (``overall``)."""
from __future__ import annotations

from typing import Sequence

from ..vocab import EVAL_SPLITS as POOLED_SPLITS
from .metrics import load_records, paired_comparison



def as_run_list(x) -> list[str]:
    """A run directory or a list of them (Hydra gives a ListConfig for +a=[r1,r2])."""
    if isinstance(x, str):
        return [x]
    return [str(v) for v in x]


def pooled_records(run_dirs: Sequence[str]) -> dict[str, list[dict]]:
    """{split: records} of every run; ids carry the run's position when there are several."""
    out: dict[str, list[dict]] = {}
    for k, d in enumerate(run_dirs):
        for split, recs in load_records(d).items():
            tag = len(run_dirs) > 1
            out.setdefault(split, []).extend({**r, "id": f"{k}:{r['id']}"} if tag else r for r in recs)
    return out


def compare_runs(a_dirs: Sequence[str], b_dirs: Sequence[str], metrics=("SR", "SPL"), n_boot: int = 2000,
                 seed: int = 0) -> dict:
    """{split: {metric: paired_comparison}} for a - b, plus ``overall`` over the evaluation splits."""
    if len(a_dirs) != len(b_dirs) or not a_dirs:
        raise ValueError(f"compare: a and b need the same number of runs (paired in order, one per seed); "
                         f"got {len(a_dirs)} and {len(b_dirs)}")
    ra, rb = pooled_records(a_dirs), pooled_records(b_dirs)
    res = {}
    for split in sorted(set(ra) & set(rb)):
        res[split] = {m: paired_comparison(ra[split], rb[split], metric=m, n_boot=n_boot, seed=seed) for m in metrics}
    pooled = [s for s in POOLED_SPLITS if s in ra and s in rb]
    if len(pooled) > 1:
        pa = [r for s in pooled for r in ra[s]]
        pb = [r for s in pooled for r in rb[s]]
        res["overall"] = {m: paired_comparison(pa, pb, metric=m, n_boot=n_boot, seed=seed) for m in metrics}
    return res
