"""One cosysairsim client connection with a timeout; every failure becomes a named simulator fault.

msgpack-rpc failures are told apart by their type: TimeoutError (no answer within the timeout,
which is also what a dropped connection looks like), TransportError / OSError (the server is
gone: refused or closed), a plain RPCError (the server answered with an error: a wrong
argument or setting, not recoverable by reconnecting), and a reply that cosysairsim cannot
decode or that fails our checks (malformed, recoverable)."""
from __future__ import annotations

from typing import Any, Callable

from ..base import SimulatorError, SimulatorFault


def _import_client():
    try:
        import cosysairsim
        import msgpackrpc
    except ImportError as e:  # the optional extra is missing
        raise SimulatorError("sim=airsim needs the AirSim client: pip install 'dbfly[airsim]' "
                             f"(cosysairsim, rpc-msgpack): {e}") from None
    return cosysairsim, msgpackrpc


def close_rpc_client(session) -> None:
    """Close a msgpackrpc.Client so that it stays closed, and stop the 1 s timeout tick it
    registered on the thread's loop (a closed client's tick would otherwise outlive it).

    rpc-msgpack 0.6 reconnects a closed client: the socket's read loop ends with an error that
    its connect() takes for a failed connect, and the transport retries while under its reconnect
    limit (close() resets the count), leaving an idle connection open for good. No retries left:
    the closed socket stays closed."""
    transport = getattr(session, "_transport", None)
    if transport is not None and hasattr(transport, "_reconnect_limit"):
        transport._reconnect_limit = 0
    try:
        session.close()
    finally:
        loop = getattr(session, "_loop", None)
        if loop is not None:
            loop.dettach_periodic_callback()


class Connection:
    """A MultirotorClient on host:port. ``call`` runs one client method and classifies faults."""

    def __init__(self, host: str, port: int, timeout_s: float, vehicle_name: str = ""):
        self.host, self.port, self.timeout_s, self.vehicle_name = host, int(port), float(timeout_s), vehicle_name
        self.airsim, self._rpc = _import_client()
        self.client = None

    @property
    def address(self) -> str:
        return f"{self.host}:{self.port}"

    def open(self) -> None:
        self.close()
        # msgpack-rpc counts timeouts in whole seconds; below 1 s it would never wait
        self.client = self.airsim.MultirotorClient(ip=self.host, port=self.port,
                                                   timeout_value=max(1, int(round(self.timeout_s))))

    def close(self) -> None:
        if self.client is None:
            return
        try:
            close_rpc_client(self.client.client)
        finally:
            self.client = None

    def call(self, what: str, fn: Callable[[Any], Any]) -> Any:
        """``fn(client)``; raises SimulatorFault (recoverable) or SimulatorError (not)."""
        if self.client is None:
            self.open()
        rpc = self._rpc
        where = f"{what} on AirSim {self.address}"
        try:
            return fn(self.client)
        except rpc.error.TimeoutError:
            raise SimulatorFault(f"{where}: no answer within {self.timeout_s:g} s (hung simulator or dropped "
                                 "connection)", "rpc_timeout") from None
        except (rpc.error.TransportError, OSError) as e:
            self.close()  # a closed msgpack-rpc session refuses every later call
            raise SimulatorFault(f"{where}: connection failed ({e}); is the scene running?", "connection") from None
        except rpc.error.RPCError as e:
            raise SimulatorError(f"{where}: AirSim answered with an error: {e}") from None
        except (AttributeError, TypeError, ValueError, KeyError, IndexError) as e:
            raise SimulatorFault(f"{where}: malformed reply ({type(e).__name__}: {e})", "malformed") from None

    def ping(self) -> bool:
        return bool(self.call("ping", lambda c: c.ping()))
