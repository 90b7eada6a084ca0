"""sim=airsim: the AirSim backend on the cosysairsim client (optional extra dbfly[airsim]).

settings (conf/sim/airsim.yaml) -> EndpointPool (fixed endpoints or scene servers) ->
one AirSimSimulator per episode flown at once; fake_server for tests without Unreal."""
from __future__ import annotations

from typing import Any, Mapping

from .settings import AirSimSettings


class AirSimFactory:
    """make_sim for the rollout engine: every simulator leases an instance from one shared pool.
    ``close()`` (called by the runner at the end) closes the scenes a scene server opened."""

    def __init__(self, settings: AirSimSettings, instances: int, **sim_kwargs):
        from .scenes import EndpointPool

        self.settings = settings
        self.pool = EndpointPool(settings, instances)
        self.sim_kwargs = sim_kwargs

    def __call__(self):
        from .simulator import AirSimSimulator

        return AirSimSimulator(self.pool, self.settings, **self.sim_kwargs)

    def close(self) -> list[str]:
        return self.pool.close()


def simulator_factory(sim_cfg: Mapping[str, Any], batch_size: int, **sim_kwargs) -> AirSimFactory:
    """From the sim config group (name / _target_ / factory ignored); instances default to eval.batch_size."""
    settings = AirSimSettings.from_config(sim_cfg)
    return AirSimFactory(settings, settings.instances or int(batch_size), **sim_kwargs)


__all__ = ["AirSimFactory", "AirSimSettings", "simulator_factory"]
