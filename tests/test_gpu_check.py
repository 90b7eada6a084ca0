""".ci/gpu_check.sh, the GPU check for one call on a lent device, run here at CPU scale: every
module its Python processes import (from dbfly or the test it runs) is in the device image's
package list or in the carried wheels, and nothing on the path imports Hydra."""
import json
import os
import re
import subprocess
import sys
from importlib.metadata import packages_distributions
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
SCRIPT = ROOT / ".ci" / "gpu_check.sh"
OURS = ("dbfly", "test_gpu_bench", "conftest", "helpers")  # code that travels with the working tree

# Loaded into every Python process of the script (PYTHONPATH): records who imports what.
SITECUSTOMIZE = '''
import atexit, builtins, json, os, sys
_orig, _direct = builtins.__import__, set()
def _hook(name, globals=None, locals=None, fromlist=(), level=0):
    if level == 0 and globals:
        caller = globals.get("__name__") or ""
        if caller == "__main__" and globals.get("__spec__") is not None:
            caller = globals["__spec__"].name  # python -m dbfly.bench.gpu_bench
        if caller.split(".")[0] in %r:
            _direct.add(name.split(".")[0])
    return _orig(name, globals, locals, fromlist, level)
builtins.__import__ = _hook
def _dump():
    with open(os.path.join(os.environ["IMPORT_LOG"], "%%d.json" %% os.getpid()), "w") as f:
        json.dump({"argv": sys.argv, "direct": sorted(_direct), "loaded": sorted({m.split(".")[0] for m in sys.modules})}, f)
atexit.register(_dump)
''' % (OURS,)


def names(path):
    return {norm(x) for x in path.read_text().splitlines() if x.strip() and not x.startswith("#")}


def norm(dist):
    return re.sub(r"[-_.]+", "-", dist).lower()


@pytest.mark.slow  # ~50 s: three Python processes, one of them tests/test_gpu_bench.py again (.ci/run runs it)
def test_gpu_check_script_runs_at_cpu_scale_on_the_image_packages_alone(tmp_path):
    hook, log, out = tmp_path / "hook", tmp_path / "imports", tmp_path / "out"
    hook.mkdir(), log.mkdir()
    (hook / "sitecustomize.py").write_text(SITECUSTOMIZE)
    # no pytest plugins from this venv: here hydra-core's own pytest plugin would load Hydra into pytest
    env = {**os.environ, "OUT": str(out), "PYTHON": sys.executable, "GPU_CHECK_SCALE": "cpu", "IMPORT_LOG": str(log),
           "PYTHONPATH": str(hook), "OMP_NUM_THREADS": "1", "PYTEST_DISABLE_PLUGIN_AUTOLOAD": "1"}
    r = subprocess.run(["bash", str(SCRIPT)], capture_output=True, text=True, env=env, timeout=400)
    assert r.returncode == 0, r.stdout[-4000:] + r.stderr[-2000:]
    # the script's three steps, their logs and both results
    assert sorted(p.name for p in out.iterdir() if p.suffix == ".log") == ["bench_ckpt_off.log", "bench_ckpt_on.log",
                                                                           "pytest.log"]
    for ckpt in ("off", "on"):
        res = json.loads((out / f"gpu_bench_ckpt_{ckpt}.json").read_text())
        assert res["result"]["activation_checkpointing"] is (ckpt == "on") and res["environment"]["torch"]
    runs = [json.loads(p.read_text()) for p in log.glob("*.json")]
    kinds = {" ".join(x["argv"][1:2]) or x["argv"][0] for x in runs}
    assert len(runs) >= 3, kinds  # pytest and the two benches
    # nothing on the bench path, nor in the test it runs, loads Hydra / OmegaConf (absent there)
    for x in runs:
        assert not {"hydra", "omegaconf", "antlr4", "hydra_plugins"} & set(x["loaded"]), x["argv"]
    # every third-party module our code imports belongs to a distribution that is there
    direct = {m for x in runs for m in x["direct"]} - set(sys.stdlib_module_names) - {"dbfly", "helpers"}
    dists = packages_distributions()
    available = names(ROOT / ".ci" / "gpu_image_packages.txt") | names(ROOT / ".ci" / "gpu_wheels.txt")
    missing = {m: dists.get(m) for m in direct if not {norm(d) for d in dists.get(m, [m])} & available}
    assert not missing, missing
    assert {"torch", "transformers", "peft", "lightning"} <= direct  # the hook saw the bench path
    # and the modules the script starts with `python -m` are there too
    assert {m.split(".")[0] for m in re.findall(r'"\$PY" -m ([\w.]+)', SCRIPT.read_text())} <= {"pip", "pytest", "dbfly"}


def test_image_package_list_holds_what_the_issue_names():
    """A guard on the copied list itself: the image's framework packages, and no Hydra."""
    image = names(ROOT / ".ci" / "gpu_image_packages.txt")
    assert {"torch", "transformers", "peft", "lightning", "numpy", "pytest"} <= image
    assert not {"hydra-core", "omegaconf", "antlr4-python3-runtime"} & image
