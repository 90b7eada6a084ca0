"""The tiny kinematic world behind the fake AirSim server (tests and a try-out without Unreal).

A multirotor that follows moveOnPath exactly (no lookahead smoothing) at the commanded speed in
simulated time (optionally overshooting the path's end by ``overshoot_m`` and coming back, as a
braking multirotor does: the released loop ends a flight when the distance to the last point
grows), axis-aligned boxes and the ground plane (z = 0, NED) to collide with, spawned
objects, and two pinhole cameras (90 deg FOV; down camera pitched -90 deg) that see flat sky /
ground colours and a square blob where the spawned target is. Images leave as AirSim's
uncompressed Scene images do: B,G,R bytes."""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dbfly.geometry import quat_to_matrix, quat_to_yaw, yaw_to_quat

SKY_RGB = (135, 206, 235)
GROUND_RGB = (90, 140, 60)
TARGET_RGB = (220, 30, 30)
SAMPLE_SPACING = 0.05  # m between collision-checked samples along a path
TARGET_SIZE = 2.0  # m, the blob's edge at scale 1


@dataclass
class Trajectory:
    """A planned path flight: samples in simulated time, where it stops and why."""

    times: np.ndarray  # (N,) s from the start of the flight
    positions: np.ndarray  # (N,3)
    yaws: np.ndarray  # (N,)
    collided_with: str | None = None  # object the flight ends against, if any
    completed: bool = True  # reached the path's end within timeout_sec

    def at(self, t: float) -> tuple[np.ndarray, float, int]:
        i = int(np.searchsorted(self.times, t, side="right") - 1)
        i = max(0, min(i, len(self.times) - 1))
        return self.positions[i], float(self.yaws[i]), i


@dataclass
class FakeWorld:
    image_size: tuple[int, int] = (64, 64)  # (H, W) of every camera, as settings.json would fix it
    boxes: list = field(default_factory=list)  # [{"name", "min": [x,y,z], "max": [x,y,z]}]
    cameras: tuple[str, ...] = ("FrontCameraRecord", "DownCameraRecord")
    ground_z: float = 0.0
    position: np.ndarray = field(default_factory=lambda: np.zeros(3))
    orientation: np.ndarray = field(default_factory=lambda: np.array([0.0, 0.0, 0.0, 1.0]))  # x,y,z,w
    sim_time_ns: int = 0
    objects: dict = field(default_factory=dict)  # name -> {"asset", "position", "orientation", "scale"}
    collision: dict | None = None  # last collision, AirSim's CollisionInfo fields
    overshoot_m: float = 0.0  # past a path's end and back along its last segment (0: stops dead on it)

    # ------------------------------------------------------------ kinematics
    def blocked(self, p: np.ndarray) -> str | None:
        if p[2] >= self.ground_z:
            return "Ground"
        for b in self.boxes:
            if np.all(p >= np.asarray(b["min"], float)) and np.all(p <= np.asarray(b["max"], float)):
                return str(b.get("name", "Box"))
        return None

    def _with_overshoot(self, path: np.ndarray) -> tuple[np.ndarray, int]:
        """The path with the overshoot legs appended, and how many points fly with the path's yaw."""
        pts = np.vstack([self.position[None], path])
        keep = len(path)
        moving = np.flatnonzero(np.linalg.norm(np.diff(pts, axis=0), axis=1) > 1e-9)
        if self.overshoot_m <= 0 or not len(moving):
            return path, keep
        u = pts[moving[-1] + 1] - pts[moving[-1]]
        end = pts[-1]
        return np.vstack([path, end + u / np.linalg.norm(u) * self.overshoot_m, end]), keep

    def plan(self, path: np.ndarray, velocity: float, timeout_sec: float, yaw_deg: float | None = None) -> Trajectory:
        """Fly from the current position through ``path`` (N,3) at ``velocity``: yaw along the path
        (drivetrain ForwardOnly), or turned to ``yaw_deg`` (an absolute yaw mode); stop at the first
        blocked sample or at timeout_sec. The overshoot legs keep the yaw."""
        path, keep = self._with_overshoot(np.asarray(path, float).reshape(-1, 3))
        yaw0 = float(quat_to_yaw(self.orientation))
        pts, yaws, ts = [self.position.copy()], [yaw0], [0.0]
        t, yaw, hit, completed = 0.0, yaw0, None, True
        prev = self.position.copy()
        for j, wp in enumerate(path):
            seg = wp - prev
            length = float(np.linalg.norm(seg))
            if length < 1e-9:
                continue
            if yaw_deg is not None:
                yaw = float(np.radians(yaw_deg))
            elif np.linalg.norm(seg[:2]) > 1e-6 and j < keep:
                yaw = float(np.arctan2(seg[1], seg[0]))
            n = max(1, int(np.ceil(length / SAMPLE_SPACING)))
            for k in range(1, n + 1):
                p = prev + seg * (k / n)
                tk = t + length * (k / n) / velocity
                if tk > timeout_sec:
                    completed = False
                    break
                hit = self.blocked(p)
                if hit:
                    break
                pts.append(p)
                yaws.append(yaw)
                ts.append(tk)
            if hit or not completed:
                break
            t += length / velocity
            prev = wp
        return Trajectory(np.array(ts), np.array(pts), np.array(yaws), hit, completed and not hit)

    def move_to(self, traj: Trajectory, index: int) -> None:
        """Put the vehicle at sample ``index`` of a flight, advancing simulated time."""
        self.position = traj.positions[index].copy()
        self.orientation = np.asarray(yaw_to_quat(traj.yaws[index]), float)
        self.sim_time_ns += int(round(traj.times[index] * 1e9))

    def collide(self, with_name: str) -> None:
        self.collision = {"has_collided": True, "object_name": with_name, "time_stamp": self.sim_time_ns,
                          "position": self.position.copy()}

    # -------------------------------------------------------------- cameras
    def render_bgr(self, camera: str) -> bytes:
        """The camera's view as B,G,R bytes (H*W*3), AirSim's uncompressed Scene layout."""
        if camera not in self.cameras:
            raise KeyError(f"camera {camera!r} not found on the vehicle (cameras: {', '.join(self.cameras)})")
        h, w = self.image_size
        img = np.empty((h, w, 3), np.uint8)
        down = camera == self.cameras[1]
        if down:
            img[:] = GROUND_RGB
        else:
            img[: h // 2] = SKY_RGB
            img[h // 2:] = GROUND_RGB
        R = quat_to_matrix(self.orientation)  # body -> world
        f = w / 2.0  # 90 deg horizontal FOV
        for obj in self.objects.values():
            rel = R.T @ (np.asarray(obj["position"], float) - self.position)  # body FRD
            # camera frame: depth, right, image-down
            depth, right, dn = (rel[2], rel[1], -rel[0]) if down else (rel[0], rel[1], rel[2])
            if depth <= 0.1:
                continue
            u, v = w / 2.0 + f * right / depth, h / 2.0 + f * dn / depth
            half = max(1.0, f * TARGET_SIZE * float(obj["scale"][0]) / depth / 2.0)
            u0, u1 = int(max(0, np.floor(u - half))), int(min(w, np.ceil(u + half)))
            v0, v1 = int(max(0, np.floor(v - half))), int(min(h, np.ceil(v + half)))
            if u0 < u1 and v0 < v1:
                img[v0:v1, u0:u1] = TARGET_RGB
        return img[..., ::-1].tobytes()

