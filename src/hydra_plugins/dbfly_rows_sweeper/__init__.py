"""`hydra/sweeper: dbfly_rows`: Hydra's basic sweeper with one more axis, the study's rows.

A study mixes rows of different kinds: a variant trained and evaluated (``variant=wo_vgsd``) and
a baseline job (``job=random``). The basic sweeper can only take cartesian products, so each row
would need a job file of its own; here a row is a list of overrides, and the rows are zipped:

    hydra:
      sweeper:
        rows: [job=random, job=fixed, variant=full, variant=wo_vgsd]
        params: {seed: "42,1"}     # crossed with every row, as in the basic sweeper

runs random/42, random/1, fixed/42, ... in that order (rows outermost)."""

from dataclasses import dataclass, field
from typing import Dict, List, Optional

from hydra._internal.core_plugins.basic_sweeper import BasicSweeper
from hydra.core.config_store import ConfigStore


@dataclass
class RowsSweeperConf:
    _target_: str = "hydra_plugins.dbfly_rows_sweeper.RowsSweeper"
    max_batch_size: Optional[int] = None
    params: Optional[Dict[str, str]] = None
    rows: List[str] = field(default_factory=list)  # each: space-separated overrides of one row


ConfigStore.instance().store(group="hydra/sweeper", name="dbfly_rows", node=RowsSweeperConf, provider="dbfly")


class RowsSweeper(BasicSweeper):
    def __init__(self, max_batch_size: Optional[int] = None, params: Optional[Dict[str, str]] = None,
                 rows: Optional[List[str]] = None) -> None:
        super().__init__(max_batch_size=max_batch_size, params=params)
        self.rows = [str(r).split() for r in (rows or [])]

    def split_arguments(self, overrides, max_batch_size):  # the basic sweeper calls it on self
        jobs = BasicSweeper.split_arguments(overrides, None)[0]
        if self.rows:
            keys = {o.split("=", 1)[0].lstrip("+~") for row in self.rows for o in row}
            jobs = [row + [o for o in job if o.split("=", 1)[0].lstrip("+~") not in keys]
                    for row in self.rows for job in jobs]
        n = len(jobs) if max_batch_size in (None, -1) else int(max_batch_size)
        return [jobs[i:i + n] for i in range(0, len(jobs), n)] or [[]]
