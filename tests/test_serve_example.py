"""examples/vehicle_client.py: observe, request, fly against dbfly-serve; hold on timeouts."""
import importlib.util
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
from serve_helpers import SlowPolicy, running_server

from dbfly.policy.remote import PolicyClient

EXAMPLE = Path(__file__).resolve().parents[1] / "examples" / "vehicle_client.py"


def _example():
    spec = importlib.util.spec_from_file_location("vehicle_client", EXAMPLE)
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


def test_vehicle_flies_the_served_waypoints():
    ex = _example()
    with running_server() as (srv, url):  # FixedPolicy: 5 waypoints 1 m apart straight ahead, never stops
        client = PolicyClient(url, timeout_s=5)
        client.connect()
        vehicle = ex.DemoVehicle(size=32)
        start = vehicle.position.copy()
        result = ex.fly(client, vehicle, "Fly to the tree", "front", "v1", max_steps=3, max_faults=2, encoding="png")
    assert result == {"steps": 3, "faults": 0, "end": "step_limit"}
    assert np.allclose(vehicle.position - start, [15.0, 0.0, 0.0]) and srv.stats["results"] == 3


def test_vehicle_holds_on_timeouts_and_gives_up_after_max_faults(tmp_path):
    with running_server(SlowPolicy(1.0)) as (srv, url):
        r = subprocess.run([sys.executable, str(EXAMPLE), "--url", url, "--timeout", "0.2", "--retries", "0",
                            "--max-faults", "2", "--max-steps", "5"], capture_output=True, text=True, timeout=60,
                           cwd=tmp_path, env={**os.environ, "OMP_NUM_THREADS": "1"})
    assert r.returncode == 2, r.stdout + r.stderr
    assert r.stdout.count("holding") == 2 and "'end': 'faults'" in r.stdout and "connected: fixed" in r.stdout
