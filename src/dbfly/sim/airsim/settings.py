"""Settings of the AirSim backend (conf/sim/airsim.yaml), checked once when the run starts."""
from __future__ import annotations

from dataclasses import dataclass, field, fields
from typing import Any, Mapping

PROTOCOLS = ("dbfly", "release")
COLOR_ORDERS = ("rgb", "bgr")
DRIVETRAINS = {"forward_only": 1, "max_degree_of_freedom": 0}  # cosysairsim.DrivetrainType values


def parse_address(text: str, what: str) -> tuple[str, int]:
    """'host:port' -> (host, port), with an error naming the setting."""
    host, sep, port = str(text).rpartition(":")
    if not sep or not host or not port.isdigit() or not 0 < int(port) < 65536:
        raise ValueError(f"sim.{what}: expected host:port, got {text!r}")
    return host, int(port)


@dataclass
class AirSimSettings:
    protocol: str = "dbfly"  # dbfly: simulated-time limits only | release: the released flight (release_flight.py)
    # where the simulators are: running AirSim instances, or the released scene server(s) that open them
    endpoints: list[str] = field(default_factory=lambda: ["127.0.0.1:41451"])
    scene_servers: list[str] = field(default_factory=list)  # host:port of each scene server; replaces endpoints
    scene_ip: str = "127.0.0.1"  # the ip argument of reopen_scenes (the machine the scenes run on)
    gpus: list[int] = field(default_factory=lambda: [0])  # GPU of each instance, cycled
    instances: int | None = None  # AirSim instances to hold (None: eval.batch_size)
    instances_per_server: int | None = None  # None: instances spread evenly over the scene servers
    vehicle_name: str = ""
    front_camera: str = "FrontCameraRecord"
    down_camera: str = "DownCameraRecord"
    image_size: list[int] | None = None  # [H, W] the cameras must deliver (settings.json); None: as delivered
    color_order: str = "rgb"  # order of the arrays handed to the policy; AirSim sends B,G,R bytes
    # flying (released settings)
    velocity: float = 1.0  # m/s
    drivetrain: str = "forward_only"
    lookahead: float = 1.0
    adaptive_lookahead: float = 0.0
    flight_time_factor: float = 3.0  # moveOnPath's simulated-time limit: factor * path length / velocity + margin
    flight_time_margin_s: float = 10.0
    # the released loop's rules (protocol=release), each ending the episode as a collision: a sample
    # under stuck_distance from the one stuck_samples - 1 earlier is stuck; a flight past wall_timeout_s
    stuck_samples: int = 20
    stuck_distance: float = 0.1
    wall_timeout_s: float = 5.0
    poll_period_s: float = 0.005  # wall seconds slept between state samples of a release flight
    # target asset
    spawn_target: bool = True
    target_object_name: str = "dbfly_target"
    spawn_blueprint: bool = False
    spawn_physics: bool = False
    # faults
    rpc_timeout_s: float = 20.0  # any single call, a whole path flight included (msgpack-rpc counts whole seconds)
    reconnect_attempts: int = 2  # pings on a fresh connection before the scene is reopened
    reconnect_wait_s: float = 0.5
    scene_open_timeout_s: float = 120.0  # wait for a reopened scene to answer ping
    scene_server_timeout_s: float = 300.0  # reopen_scenes can take minutes (the released server sleeps 10 s)

    @classmethod
    def from_config(cls, cfg: Mapping[str, Any]) -> "AirSimSettings":
        known = {f.name for f in fields(cls)}
        data = {k: v for k, v in dict(cfg).items() if k not in ("name", "_target_", "factory")}
        unknown = sorted(set(data) - known)
        if unknown:
            raise ValueError(f"sim: unknown AirSim setting(s) {unknown}; known: {sorted(known)}")
        s = cls(**data)
        s.validate()
        return s

    def validate(self) -> None:
        if self.protocol not in PROTOCOLS:
            raise ValueError(f"sim.protocol must be one of {PROTOCOLS}, got {self.protocol!r}")
        if self.color_order not in COLOR_ORDERS:
            raise ValueError(f"sim.color_order must be one of {COLOR_ORDERS}, got {self.color_order!r}")
        if self.drivetrain not in DRIVETRAINS:
            raise ValueError(f"sim.drivetrain must be one of {sorted(DRIVETRAINS)}, got {self.drivetrain!r}")
        if self.image_size is not None:
            self.image_size = [int(v) for v in self.image_size]
            if len(self.image_size) != 2 or min(self.image_size) <= 0:
                raise ValueError(f"sim.image_size must be [H, W] or null, got {self.image_size!r}")
        self.endpoints = [str(e) for e in (self.endpoints or [])]
        self.scene_servers = [str(e) for e in (self.scene_servers or [])]
        self.gpus = [int(g) for g in (self.gpus or [0])]
        for e in self.endpoints:
            parse_address(e, "endpoints")
        for e in self.scene_servers:
            parse_address(e, "scene_servers")
        if not self.endpoints and not self.scene_servers:
            raise ValueError("sim: give sim.endpoints (running AirSim instances) or sim.scene_servers")
        if self.velocity <= 0 or self.rpc_timeout_s <= 0 or self.poll_period_s <= 0:
            raise ValueError("sim.velocity, sim.rpc_timeout_s and sim.poll_period_s must be > 0")
        if self.stuck_samples < 1:
            raise ValueError(f"sim.stuck_samples must be >= 1, got {self.stuck_samples}")

    @property
    def release_rules(self) -> bool:
        return self.protocol == "release"

    @property
    def drivetrain_value(self) -> int:
        return DRIVETRAINS[self.drivetrain]


RELEASED_CLOCK_SPEED = 10  # the released settings.json: 10 simulated seconds per wall second


def settings_json(api_port: int = 41451, image_size: int = 1024, clock_speed: float = RELEASED_CLOCK_SPEED) -> dict:
    """An instance's settings.json as released (cameras, 90 deg FOV, ClockSpeed 10). The clock speed
    and the release protocol's 5 s wall-clock rule go together: a flight may last
    wall_timeout_s x ClockSpeed simulated seconds (50 s, 50 m at 1 m/s; at ClockSpeed 1 only 5 m,
    less than one decision's five waypoints often span)."""
    def camera(x, pitch):
        return {"X": x, "Y": 0, "Z": 0, "Pitch": pitch, "Roll": 0, "Yaw": 0,
                "CaptureSettings": [{"ImageType": 0, "Width": image_size, "Height": image_size, "FOV_Degrees": 90}]}

    return {"SettingsVersion": 1.2, "SimMode": "Multirotor", "ClockSpeed": clock_speed, "ViewMode": "NoDisplay",
            "ApiServerPort": int(api_port),
            "Vehicles": {"Drone_1": {"VehicleType": "SimpleFlight", "AutoCreate": True, "X": 0, "Y": 0, "Z": 0,
                                     "Cameras": {"FrontCameraRecord": camera(1, 0), "DownCameraRecord": camera(0, -90)}}}}

