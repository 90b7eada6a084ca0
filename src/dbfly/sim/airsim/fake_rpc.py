"""The msgpack-rpc serving loop of the fake servers (fake_server.py): faults injected per call,
and only the dispatcher's API served.

The API of a dispatcher is the public methods of its class; anything else a request names
(dunders such as ``__class__``, private helpers, attributes, unknown names) gets an RPC error
naming it, as the real AirSim answers an unknown function, and the server goes on serving."""
from __future__ import annotations

import asyncio
import inspect
import os

RESPONSE = 1  # msgpack-rpc message type
CONTROL_PREFIX = "fake_"


def api_methods(cls: type) -> frozenset[str]:
    """The names a dispatcher class serves: its public methods (defined or inherited)."""
    return frozenset(n for n, _ in inspect.getmembers(cls, inspect.isfunction) if not n.startswith("_"))


def refusal(method: str) -> str:
    return f"'{method}' method not found (not an RPC of the fake server)"


def serve(dispatcher, port: int = 0) -> None:
    """Serve ``dispatcher`` on 127.0.0.1:port (0: a free port) until the parent goes away."""
    import msgpackrpc
    from msgpackrpc.compat import force_str
    from msgpackrpc.transport import tcp
    from tornado import ioloop, netutil

    served = api_methods(type(dispatcher))

    class FaultServer(msgpackrpc.Server):
        async def on_request(self, sendable, msgid, method, param):
            method = force_str(method)
            if not method.startswith(CONTROL_PREFIX):
                dispatcher.calls.append([method, list(param)])
            if method not in served:  # refused before any fault: an armed fault stays for the API
                await self._send(sendable, msgid, refusal(method), None)
                return
            fault = None if method.startswith(CONTROL_PREFIX) or not hasattr(dispatcher, "faults") else \
                dispatcher.faults.take(method, ("delay", "drop", "malformed", "crash", "error"))
            kind = fault["fault"] if fault else None
            if kind == "crash":
                os._exit(3)  # the scene process dies mid-call, as a crashed Unreal binary does
            if kind == "drop":
                sendable.close()
                return
            if kind == "delay":
                await asyncio.sleep(float(fault.get("seconds", 5.0)))
            error, result = None, None
            try:
                if kind == "error":
                    raise RuntimeError(str(fault.get("message", f"injected error in {method}")))
                result = getattr(dispatcher, method)(*param)
                if kind == "malformed":
                    result = dispatcher._corrupt(method, result)
            except Exception as e:  # noqa: BLE001 - an RPC error reply, as the real server sends
                error = str(e)
            if isinstance(result, asyncio.Future):  # a path flight answers when it ends
                asyncio.ensure_future(self._later(sendable, msgid, result))
                return
            await self._send(sendable, msgid, error, result)

        async def _later(self, sendable, msgid, fut):
            await self._send(sendable, msgid, None, await fut)

        @staticmethod
        async def _send(sendable, msgid, error, result):
            try:
                await sendable.send_message([RESPONSE, msgid, error, result])
            except Exception:  # noqa: BLE001 - the client went away (e.g. it timed out and reconnected)
                pass

    class Transport:
        def __init__(self, server):
            self._server = server

    loop = msgpackrpc.Loop()
    server = FaultServer(dispatcher, loop=loop)
    mp = tcp.MessagePackServer(Transport(server))
    socks = netutil.bind_sockets(port, "127.0.0.1")
    mp.add_sockets(socks)
    parent = os.getppid()

    def watch_parent():  # no orphans: a fake scene dies with whoever started it
        if os.getppid() != parent:
            if hasattr(dispatcher, "_kill_all"):
                dispatcher._kill_all()
            os._exit(0)

    ioloop.PeriodicCallback(watch_parent, 300).start()
    print(f"LISTENING {socks[0].getsockname()[1]}", flush=True)
    loop.start()
