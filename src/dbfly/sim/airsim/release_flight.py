"""One decision's flight as the released evaluation flies it (sim.protocol=release).

AirVLNSimulatorClientTool.move_path_by_waypoints_qwenvl, in this backend's terms:
- consecutive duplicate waypoints are dropped (np.allclose, atol 1e-4);
- all-zero body waypoints (world points all at the current pose) fly nothing;
- a single remaining point flies moveToPositionAsync at 1 m/s with an absolute yaw of 0 (the
  client's defaults otherwise: MaxDegreeOfFreedom, no time limit), or nothing within 0.2 m;
- otherwise moveOnPathAsync (ForwardOnly, lookahead 1, adaptive 0, no time limit) while the
  state is polled every ~5 ms: aiming at path point i, the flight moves on to point i+1 on the
  first sample farther from point i than the sample before; past the last point it hovers. The
  pose logged is that sample's, from before the hover.
- a stuck flight (a sample under 0.1 m from the one 19 samples earlier) and one past 5 wall
  seconds end at once with the collision flag set: the episode ends as a failure."""
from __future__ import annotations

from collections import Counter, deque

import numpy as np

DUPLICATE_ATOL = 1e-4  # m: remove_consecutive_duplicates' np.allclose tolerance
SINGLE_POINT_MIN_M = 0.2  # m: a single point nearer than this is not flown
NO_TIME_LIMIT = 3e38  # the client's default timeout_sec, which the release leaves in place
FAR = 10000.0  # the released loop's initial distance to the aimed-at point


def drop_consecutive_duplicates(points: np.ndarray, atol: float = DUPLICATE_ATOL) -> np.ndarray:
    """The waypoints without consecutive repeats (np.allclose with its default rtol, as released)."""
    pts = np.asarray(points, float).reshape(-1, 3)
    keep = [pts[0]] if len(pts) else []
    for p in pts[1:]:
        if not np.allclose(p, keep[-1], atol=atol):
            keep.append(p)
    return np.array(keep).reshape(-1, 3)


def flies_nothing(path: np.ndarray, start: np.ndarray) -> bool:
    """All-zero body waypoints: every world point at the current position."""
    return len(path) == 0 or (len(path) == 1 and np.allclose(path[0], start, rtol=0.0, atol=1e-9))


class PathEnd:
    """The released end-of-path rule: aim at each point in turn, move on when the distance to it
    grows; True once the distance to the last point grows."""

    def __init__(self, path: np.ndarray):
        self.path, self.index, self.distance = np.asarray(path, float), 0, FAR

    def passed(self, position: np.ndarray) -> bool:
        d = float(np.linalg.norm(np.asarray(position, float) - self.path[self.index]))
        if d > self.distance:
            self.index += 1
            if self.index == len(self.path):
                return True
            self.distance = FAR  # the next sample starts the next point's distances
        else:
            self.distance = d
        return False


class Stuck:
    """The released stuck rule: a window of ``samples`` positions (deque(maxlen=20)); once full,
    the newest under ``distance`` from the oldest (19 samples earlier) is stuck."""

    def __init__(self, samples: int = 20, distance: float = 0.1):
        self.window, self.distance = deque(maxlen=int(samples)), float(distance)

    def stuck(self, position: np.ndarray) -> bool:
        p = np.asarray(position, float)
        self.window.append(p)
        if len(self.window) < self.window.maxlen:
            return False
        oldest = self.window.popleft()
        return bool(np.linalg.norm(oldest - p) < self.distance)


def fly_release(sim, waypoints: np.ndarray) -> tuple[tuple, list, bool, Counter]:
    """Fly one decision on an AirSimSimulator as released: (logged state, polled positions,
    collision flag, counted events)."""
    s, a, v = sim.s, sim.airsim, sim.s.vehicle_name
    state = sim._state
    start = state[0]
    events: Counter = Counter()
    path = drop_consecutive_duplicates(waypoints)
    if flies_nothing(path, start):
        events["release_nothing_flown"] += 1
        return state, [], False, events
    if len(path) == 1:  # moveToPositionAsync(x, y, z, velocity=1, yaw_mode=YawMode(is_rate=False)).join()
        if np.linalg.norm(path[0] - start) > SINGLE_POINT_MIN_M:
            x, y, z = map(float, path[0])
            events["release_move_to_position"] += 1
            sim._call("moveToPosition", lambda c: c.moveToPositionAsync(
                x, y, z, s.velocity, NO_TIME_LIMIT, 0, a.YawMode(False, 0.0), -1, 1, v).join())
        state = sim._read_state()
        return state, [state[0]], False, events
    pts = [a.Vector3r(*map(float, p)) for p in path]
    fut = sim._call("moveOnPath", lambda c: c.moveOnPathAsync(pts, s.velocity, NO_TIME_LIMIT, s.drivetrain_value,
                                                               a.YawMode(False, 0.0), s.lookahead,
                                                               s.adaptive_lookahead, v))
    end, stuck, samples = PathEnd(path), Stuck(s.stuck_samples, s.stuck_distance), []
    t0 = sim.clock()
    while True:
        sim.sleep(s.poll_period_s)
        if sim.clock() - t0 > s.wall_timeout_s:
            events["release_timeout"] += 1
            break
        state = sim._read_state()
        samples.append(state[0])
        if stuck.stuck(state[0]):
            events["release_stuck"] += 1
            break
        if end.passed(state[0]):
            events["release_path_end"] += 1
            sim._call("hover", lambda c: c.hoverAsync(v).join())
            sim._call("moveOnPath", lambda c: fut.get())  # hover ended it: collect the reply
            return state, samples, False, events
    sim._call("cancelLastTask", lambda c: c.cancelLastTask(v))  # the episode ends here
    return state, samples, True, events
