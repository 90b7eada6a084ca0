"""Run directory names (the `dbfly_run_name` resolver of conf/eval_app.yaml)."""
from __future__ import annotations

import re
from pathlib import Path


def run_name(run, default: str) -> str:
    """A re-evaluation's run directory name: the job's own directory name without its sweep number."""
    return re.sub(r"^\d+_", "", Path(str(run)).name) if run else default
