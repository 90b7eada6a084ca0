"""The demo's baselines fly byte for byte as they did: records and metrics.json of dbfly-eval
policy=random|fixed|expert on the tiny benchmark, against digests committed in tests/golden/.

A refactor changes none of these values. A deliberate change of behaviour (a new protocol rule,
a new record field) rewrites the digests with DBFLY_UPDATE_GOLDEN=1 and says so in its commit.

The digest is of the JSON with every float rounded to 9 significant digits, not of the raw bytes: the
last bits of numpy's float64 transcendental functions depend on the CPU (its SIMD routines; on
2026-12-17 the raw digests committed on an earlier machine failed on one without AVX-512, in the
waypoints' 15th-17th digits, with the code unchanged), and a golden test must fail on behaviour, not on
the machine it runs on. Fields, order, integers, strings and every float to 9 digits are still pinned."""
import hashlib
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

GOLDEN = Path(__file__).parent / "golden" / "baselines_tiny.sha256"
FILES = ("records/test.jsonl", "records/unobject.jsonl", "records/unscene.jsonl", "metrics.json")


def _rounded(value):
    if isinstance(value, float):
        return float(f"{value:.9g}")
    if isinstance(value, dict):
        return {k: _rounded(v) for k, v in value.items()}
    if isinstance(value, list):
        return [_rounded(v) for v in value]
    return value


def canonical_digest(path: Path) -> str:
    """sha256 of the file's JSON values (one document, or one per line) with floats to 9 significant digits."""
    text = path.read_text(encoding="utf-8")
    docs = [json.loads(line) for line in text.splitlines() if line.strip()] if path.suffix == ".jsonl" else [json.loads(text)]
    return hashlib.sha256("\n".join(json.dumps(_rounded(d)) for d in docs).encode()).hexdigest()


def test_the_digest_ignores_the_last_float_digits_only(tmp_path):
    a, b, c, d = (tmp_path / f"{n}.jsonl" for n in "abcd")
    a.write_text('{"x": 0.1234567891234567, "n": 3, "s": "stop"}\n')
    b.write_text('{"x": 0.1234567891234569, "n": 3, "s": "stop"}\n')  # an ulp-level difference
    c.write_text('{"x": 0.1234567991234567, "n": 3, "s": "stop"}\n')  # the 8th digit
    d.write_text('{"n": 3, "x": 0.1234567891234567, "s": "stop"}\n')  # field order
    assert canonical_digest(a) == canonical_digest(b)
    assert len({canonical_digest(a), canonical_digest(c), canonical_digest(d)}) == 3


def _golden() -> dict[str, str]:
    return dict(line.split() for line in GOLDEN.read_text().splitlines() if line.strip())


@pytest.mark.parametrize("policy", ["random", "fixed", "expert"])
def test_baseline_records_are_unchanged(policy, tiny_bench, tmp_path):
    r = subprocess.run([sys.executable, "-m", "dbfly.cli.eval", f"policy={policy}", "tracking=none", "eval.rerun=none",
                        "eval.progress=false", f"data.root={tiny_bench}", "data.split=all", f"hydra.run.dir={tmp_path}"],
                       capture_output=True, text=True, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 0, r.stdout + r.stderr
    got = {f"{policy}/{f}": canonical_digest(tmp_path / f) for f in FILES}
    if os.environ.get("DBFLY_UPDATE_GOLDEN"):
        GOLDEN.write_text("".join(f"{k} {v}\n" for k, v in {**_golden(), **got}.items()))
    assert got == {k: v for k, v in _golden().items() if k.startswith(f"{policy}/")}
