"""A vehicle flying with a policy served by dbfly-serve: observe, request, fly.

    DBFLY_SERVE_API_KEY=... python examples/vehicle_client.py --url ws://GPU-HOST:8765 \\
        --instruction "Fly to the white building with a flat roof" --prior front

`DemoVehicle` stands in for the aircraft: replace its three methods with your autopilot and
cameras (observe: the front and down RGB views and the odometry pose in NED / [x, y, z, w];
fly: the five world-frame waypoints; hold: hover in place). The loop is the evaluator's:
corridor state from odometry, one decision per step, waypoints from the body frame to the
world frame, stop when the decision says so.

Safety: a reply that does not come within --timeout, or a server that stays unreachable after
the client's reconnects, makes the vehicle hold (hover); --max-faults consecutive faults end
the flight. The handshake is checked against --variant before take-off.
"""
from __future__ import annotations

import argparse
import sys

import numpy as np

from dbfly.deliberation.corridor import corridor_state_online
from dbfly.deliberation.presets import get_thresholds
from dbfly.geometry import body_to_world, quat_to_yaw, yaw_to_quat
from dbfly.model.loading import resize_views
from dbfly.decision import Decision
from dbfly.vocab import CORRIDOR_STATES
from dbfly.policy.remote import PolicyClient, RemoteError, RemoteTimeout, RemoteUnavailable, api_key_from
from dbfly.policy.wire import encode_item


class DemoVehicle:
    """A kinematic stand-in: it is wherever its last waypoint was, facing along its last leg."""

    def __init__(self, size: int = 128):
        self.position, self.orientation = np.array([0.0, 0.0, -20.0]), yaw_to_quat(0.0)
        self.size, self.flown = size, 0

    def observe(self):
        yaw = float(quat_to_yaw(self.orientation))
        sky = np.linspace(120, 220, self.size, dtype=np.uint8)[:, None, None]
        front = np.broadcast_to(sky, (self.size, self.size, 3)).copy()
        front[..., 0] = np.uint8(int(128 + 100 * np.sin(yaw)))  # the view changes as the vehicle turns
        down = np.full((self.size, self.size, 3), (60, 110, 60), np.uint8)
        return front, down, self.position.copy(), self.orientation.copy()

    def fly(self, waypoints_world: np.ndarray) -> None:
        leg = waypoints_world[-1] - (waypoints_world[-2] if len(waypoints_world) > 1 else self.position)
        if np.linalg.norm(leg[:2]) > 1e-6:
            self.orientation = yaw_to_quat(float(np.arctan2(leg[1], leg[0])))
        self.position = np.asarray(waypoints_world[-1], float)
        self.flown += 1

    def hold(self) -> None:
        pass


def check_handshake(meta: dict, variant: str) -> None:
    served = (meta.get("variant") or {}).get("name")
    if served is not None and served != variant:
        raise SystemExit(f"the server flies variant {served}, this vehicle expects {variant}")


def fly(client: PolicyClient, vehicle, instruction: str, prior: str, episode_id: str, max_steps: int,
        max_faults: int, encoding: str) -> dict:
    """One flight; what happened (steps, faults, why it ended)."""
    th = get_thresholds("paper")
    _, _, start_p, start_q = vehicle.observe()
    size = (client.handshake or {}).get("image_size")
    faults = 0
    for step in range(max_steps):
        front, down, p, q = vehicle.observe()
        if size:  # the server's own bicubic resize, done here: the same model input, a fraction of the bytes
            front, down = resize_views((front, down), int(size))
        corridor = CORRIDOR_STATES[int(corridor_state_online(p, start_p, start_q, prior, th))]
        pose = type("Pose", (), {"position": p, "orientation_xyzw": q})
        item = encode_item(episode_id, step, instruction, prior, corridor, front, down, pose, encoding)
        try:
            decision = Decision.from_dict(client.act([item])[0])
        except (RemoteTimeout, RemoteUnavailable, RemoteError) as e:
            faults += 1
            print(f"step {step}: no decision ({type(e).__name__}: {e}); holding", flush=True)
            vehicle.hold()
            if faults >= max_faults:
                return {"steps": step + 1, "faults": faults, "end": "faults"}
            continue
        faults = 0
        vehicle.fly(body_to_world(decision.waypoints_body, p, q))
        t = client.last_timing
        print(f"step {step}: {decision.action or '-'} stop={decision.stop} parse_ok={decision.parse_ok} "
              f"round trip {t.get('roundtrip_ms', 0):.0f} ms (inference {t.get('inference_ms', 0):.0f} ms)", flush=True)
        if decision.stop:
            return {"steps": step + 1, "faults": 0, "end": "stop"}
    return {"steps": max_steps, "faults": faults, "end": "step_limit"}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--url", default="ws://127.0.0.1:8765")
    ap.add_argument("--instruction", default="Fly to the white building with a flat roof")
    ap.add_argument("--prior", default="front", choices=["front_left", "front", "front_right", "down"])
    ap.add_argument("--variant", default="full")
    ap.add_argument("--episode-id", default="flight-1")
    ap.add_argument("--max-steps", type=int, default=100)
    ap.add_argument("--timeout", type=float, default=5.0, help="seconds to wait for a decision before holding")
    ap.add_argument("--retries", type=int, default=3)
    ap.add_argument("--max-faults", type=int, default=3)
    ap.add_argument("--encoding", default="png", choices=["raw", "png", "jpeg"])
    a = ap.parse_args(argv)
    client = PolicyClient(a.url, api_key=api_key_from("DBFLY_SERVE_API_KEY", None), timeout_s=a.timeout,
                          retries=a.retries, check_handshake=lambda m: check_handshake(m, a.variant))
    meta = client.connect_waiting(30.0)
    print(f"connected: {meta['policy']} (variant {(meta.get('variant') or {}).get('name')}, "
          f"model {meta.get('model')}, {meta.get('image_size')} px views)", flush=True)
    vehicle = DemoVehicle(size=meta.get("image_size") or 128)
    result = fly(client, vehicle, a.instruction, a.prior, a.episode_id, a.max_steps, a.max_faults, a.encoding)
    client.close()
    print(f"flight ended: {result}; client counters {dict(client.stats)}", flush=True)
    return 0 if result["end"] != "faults" else 2


if __name__ == "__main__":
    sys.exit(main())
