"""Where the AirSim instances are: fixed endpoints, or scenes opened through the released scene server.

The engine flies up to eval.batch_size episodes at once, each on its own AirSim instance: the
EndpointPool hands one to each simulator (lease / release) and reopens a scene when an episode
needs another scene than its instance has open, or when the instance crashed.

The released scene server (a msgpack-rpc service: ping, reopen_scenes(ip, [[scene, gpu], ...])
-> [ok, [ip, ports]], close_scenes(ip)) closes every scene it opened before on each
reopen_scenes. So the instances of one server are reopened together: the other episodes on it
are interrupted and re-run (counted as sim_faults.scene_reopened, no retry used). With batch
sizes > 1, one scene server per instance (sim.scene_servers) keeps reopens apart."""
from __future__ import annotations

import logging
import math
from dataclasses import dataclass

from ..base import SimulatorError, SimulatorFault
from .connection import close_rpc_client
from .settings import AirSimSettings, parse_address

log = logging.getLogger("dbfly.sim.airsim")


class SceneServerClient:
    def __init__(self, address: str, timeout_s: float):
        self.address = address
        self.host, self.port = parse_address(address, "scene_servers")
        self.timeout_s = float(timeout_s)

    def _call(self, method: str, *args):
        import msgpackrpc

        client = msgpackrpc.Client(msgpackrpc.Address(self.host, self.port), timeout=max(1, int(self.timeout_s)))
        try:
            return client.call(method, *args)
        except msgpackrpc.error.TimeoutError:
            raise SimulatorFault(f"scene server {self.address}: {method} got no answer within {self.timeout_s:g} s",
                                 "scene_server") from None
        except (msgpackrpc.error.TransportError, OSError) as e:
            raise SimulatorFault(f"scene server {self.address}: {method} failed to connect ({e}); is the scene "
                                 "server running?", "scene_server") from None
        except msgpackrpc.error.RPCError as e:
            raise SimulatorError(f"scene server {self.address}: {method} answered with an error: {e}") from None
        finally:
            close_rpc_client(client)

    def ping(self) -> bool:
        return bool(self._call("ping"))

    def reopen_scenes(self, ip: str, items: list[tuple[str, int]]) -> list[int]:
        """Open one AirSim instance per (scene, gpu); their RPC ports, in order."""
        res = self._call("reopen_scenes", ip, [[str(s), int(g)] for s, g in items])
        ok = isinstance(res, (list, tuple)) and len(res) == 2 and res[0] is True
        ports = res[1][1] if ok and isinstance(res[1], (list, tuple)) and len(res[1]) == 2 else None
        if not ok or not isinstance(ports, (list, tuple)) or len(ports) != len(items) \
                or not all(isinstance(p, int) for p in ports):
            raise SimulatorFault(f"scene server {self.address}: reopen_scenes({ip!r}, {items}) failed: {res!r} "
                                 "(a scene binary missing or failing to start?)", "scene_open_failed")
        return [int(p) for p in ports]

    def close_scenes(self, ip: str) -> bool:
        return bool(self._call("close_scenes", ip))


@dataclass
class Endpoint:
    index: int
    host: str
    port: int | None  # None until a scene server opened the instance
    server: SceneServerClient | None = None
    gpu: int = 0
    scene: str | None = None  # scene open on the instance (known only through a scene server)
    generation: int = 0  # bumped on every reopen; an older generation means the episode was interrupted
    leased: bool = False

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"


class EndpointPool:
    def __init__(self, settings: AirSimSettings, instances: int):
        self.s = settings
        self.reopens = 0
        instances = int(instances)
        if instances < 1:
            raise ValueError(f"sim.instances must be >= 1, got {instances}")
        if settings.scene_servers:
            servers = [SceneServerClient(a, settings.scene_server_timeout_s) for a in settings.scene_servers]
            per = int(settings.instances_per_server or math.ceil(instances / len(servers)))
            if per * len(servers) < instances:
                raise ValueError(f"{instances} AirSim instances requested but {len(servers)} scene server(s) x "
                                 f"sim.instances_per_server={per} hold only {per * len(servers)}")
            self.endpoints = [Endpoint(i, settings.scene_ip, None, servers[i // per],
                                       settings.gpus[i % len(settings.gpus)]) for i in range(instances)]
        else:
            if instances > len(settings.endpoints):
                raise ValueError(f"{instances} episodes at once (eval.batch_size / sim.instances) need {instances} "
                                 f"AirSim instances, but sim.endpoints lists {len(settings.endpoints)}: "
                                 f"{settings.endpoints}; lower eval.batch_size or add endpoints")
            self.endpoints = [Endpoint(i, *parse_address(a, "endpoints")) for i, a in
                              enumerate(settings.endpoints[:instances])]

    def lease(self) -> Endpoint:
        for e in self.endpoints:
            if not e.leased:
                e.leased = True
                return e
        raise SimulatorError(f"all {len(self.endpoints)} AirSim instances are in use: eval.batch_size exceeds "
                             "sim.instances")

    def release(self, e: Endpoint) -> None:
        e.leased = False

    def ensure_scene(self, e: Endpoint, scene: str) -> bool:
        """Open ``scene`` on the instance if it is not open there; True if a reopen happened."""
        if e.server is None or (e.scene == scene and e.port is not None):
            return False
        self.reopen(e, scene)
        return True

    def reopen(self, e: Endpoint, scene: str | None = None) -> None:
        """(Re)open the instance's scene through its scene server, with the instances sharing it."""
        if e.server is None:
            raise SimulatorFault(f"AirSim at {e.address} is not answering and no scene server is configured to "
                                 "reopen it (sim.scene_servers)", "scene_down")
        group = [x for x in self.endpoints if x.server is e.server]
        wanted = scene or e.scene
        if wanted is None:
            raise SimulatorError(f"instance {e.index}: no scene to reopen")
        items = [(wanted if x is e else (x.scene or wanted), x.gpu) for x in group]
        log.info("reopen_scenes on %s: %s", e.server.address, items)
        ports = e.server.reopen_scenes(self.s.scene_ip, items)
        self.reopens += 1
        for x, (sc, _), port in zip(group, items, ports):
            x.port, x.scene = port, sc
            x.generation += 1

    def close(self) -> list[str]:
        """close_scenes on every scene server; the failures, named (the run's results are kept)."""
        problems = []
        for server in {id(e.server): e.server for e in self.endpoints if e.server is not None}.values():
            try:
                server.close_scenes(self.s.scene_ip)
            except SimulatorError as err:
                problems.append(str(err))
                log.warning("close_scenes failed: %s", err)
        return problems
