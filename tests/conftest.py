import os
import sys
from pathlib import Path

import pytest

if os.environ.get("PYTEST_XDIST_WORKER"):  # make test runs two workers on 2 cores: one torch thread each, not four
    os.environ.setdefault("OMP_NUM_THREADS", "1")

sys.path.insert(0, str(Path(__file__).parent))

TINY = {"train": 8, "test": 6, "unobject": 4, "unscene": 4}


@pytest.fixture(scope="session")
def tiny_bench(tmp_path_factory):
    """A small procedural benchmark shared by the evaluation tests (generated in-process)."""
    import yaml

    from dbfly.sim.benchmark import generate_benchmark

    conf = Path(__file__).resolve().parents[1] / "conf" / "benchmark" / "small.yaml"
    cfg = yaml.safe_load(conf.read_text())
    cfg.update(splits=dict(TINY), workers=1, seed=3)
    root = tmp_path_factory.mktemp("tiny") / "bench"
    generate_benchmark(cfg, root)
    return root
