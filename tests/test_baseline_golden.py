"""The demo's baselines fly byte for byte as they did: records and metrics.json of dbfly-eval
policy=random|fixed|expert on the tiny benchmark, against digests committed in tests/golden/.

A refactor changes none of these bytes. A deliberate change of behaviour (a new protocol rule,
a new record field) rewrites the digests with DBFLY_UPDATE_GOLDEN=1 and says so in its commit."""
import hashlib
import os
import subprocess
import sys
from pathlib import Path

import pytest

GOLDEN = Path(__file__).parent / "golden" / "baselines_tiny.sha256"
FILES = ("records/test.jsonl", "records/unobject.jsonl", "records/unscene.jsonl", "metrics.json")


def _golden() -> dict[str, str]:
    return dict(line.split() for line in GOLDEN.read_text().splitlines() if line.strip())


@pytest.mark.parametrize("policy", ["random", "fixed", "expert"])
def test_baseline_records_are_unchanged(policy, tiny_bench, tmp_path):
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", f"policy={policy}", "tracking=none", "eval.rerun=none",
                        "eval.progress=false", f"data.root={tiny_bench}", "data.split=all", f"hydra.run.dir={tmp_path}"],
                       capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stdout + r.stderr
    got = {f"{policy}/{f}": hashlib.sha256((tmp_path / f).read_bytes()).hexdigest() for f in FILES}
    if os.environ.get("DBFLY_UPDATE_GOLDEN"):
        GOLDEN.write_text("".join(f"{k} {v}\n" for k, v in {**_golden(), **got}.items()))
    assert got == {k: v for k, v in _golden().items() if k.startswith(f"{policy}/")}
