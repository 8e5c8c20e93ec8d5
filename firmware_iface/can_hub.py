"""A loopback-only CAN hub: python-can-remote's websocket bridge backed by a virtual bus.

Lets two OS processes talk CAN without kernel CAN (no vcan, no multicast)::

    python -m firmware_iface.can_hub --port 54701          # prints the link string, runs
    iaco-sim     --link can:remote:127.0.0.1:54701         # vehicle side (any CanLink URL)
    iaco-onboard --link can:remote:127.0.0.1:54701         # companion side

How python-can-remote works: ``can_remote.RemoteServer`` is an HTTP server; each websocket
client gets its *own* ``can.Bus`` opened in the server process from the server's config, and
the server relays frames both ways.  With ``interface="virtual"`` and one channel name, the
per-client virtual buses see each other's frames, so the server is a hub.

What this module changes about the stock server:

* binds only to loopback (127.0.0.0/8 or ::1; ``localhost`` means 127.0.0.1) and refuses
  anything else with ``ValueError``;
* ignores the client's bus config (stock server merges it into ``can.Bus(**config)``, so a
  client could pick another interface) and always passes ``ignore_config=True``;
* does not serve the trace web page: the stock handler joins the raw request path onto its
  package directory, so ``GET /../../x`` reads files outside it;
* times out a client that never sends its bus request (stock waits forever).
"""

from __future__ import annotations

import argparse
import ipaddress
import itertools
import logging
import os
import signal
import socket
import sys
import threading

from can_remote.protocol import RemoteProtocolBase
from can_remote.server import ClientRequestHandler, RemoteServer, RemoteServerProtocol
from can_remote.websocket import WebSocket

import can

log = logging.getLogger(__name__)

DEFAULT_PORT = 54701
_hub_ids = itertools.count()


def check_loopback(host: str) -> str:
    """The literal loopback address for ``host``; ``ValueError`` for anything else (no DNS)."""
    h = host.strip().strip("[]")
    if h.lower() == "localhost":
        return "127.0.0.1"
    try:
        ip = ipaddress.ip_address(h)
    except ValueError:
        raise ValueError(f"CAN hub host must be a loopback address, got {host!r}") from None
    if not ip.is_loopback:
        raise ValueError(f"CAN hub host must be a loopback address (127.0.0.0/8 or ::1), got {host!r}")
    return str(ip)


class _HubProtocol(RemoteServerProtocol):
    """Stock server protocol, but the bus config is the hub's alone."""

    def __init__(self, config: dict, websocket: WebSocket):  # noqa: D401 - replaces the stock __init__
        RemoteProtocolBase.__init__(self, websocket)
        event = self.recv(5.0)
        if not isinstance(event, dict) or event.get("type") != "bus_request":
            raise ConnectionError("client did not send a bus request")
        self.config = dict(config)
        self.bus = can.Bus(**self.config)
        self.send_bus_response(self.bus.channel_info)
        self.running = True
        self._send_tasks = {}
        self._send_thread = threading.Thread(target=self._send_to_client, daemon=True)


class _HubHandler(ClientRequestHandler):
    def send_trace_webpage(self) -> None:
        self.send_error(404)

    def start_websocket(self) -> None:
        self.send_response(101)
        self.send_header("Upgrade", "WebSocket")
        self.send_header("Connection", "Upgrade")
        from can_remote.websocket import get_accept_key
        self.send_header("Sec-WebSocket-Accept", get_accept_key(self.headers["Sec-WebSocket-Key"]))
        offered = [p.strip() for p in self.headers.get("Sec-WebSocket-Protocol", "can.json.v1").split(",")]
        proto = "can.binary+json.v1" if "can.binary+json.v1" in offered else "can.json.v1"
        self.send_header("Sec-WebSocket-Protocol", proto)
        self.end_headers()
        ws = WebSocket(None, proto, sock=self.request)
        try:
            protocol = _HubProtocol(self.server.config, ws)
        except Exception as exc:  # noqa: BLE001 - one bad client must not hurt the hub
            log.warning("can_hub: client %s refused: %s", self.address_string(), exc)
            return
        self.server.clients.append(protocol)
        try:
            protocol.run()
        finally:
            self.server.clients.remove(protocol)


class CanHub(RemoteServer):
    """A running hub: ``with CanHub() as hub: open_link(hub.url, ...)``.

    ``port=0`` picks a free port.  ``channel`` names the backing virtual bus (unique by
    default; pass a name to bridge an in-process ``can:virtual:NAME`` bus to remote clients)."""

    def __init__(self, host: str = "127.0.0.1", port: int = 0, channel: str | None = None):
        host = check_loopback(host)
        self.address_family = socket.AF_INET6 if ":" in host else socket.AF_INET
        self.channel = channel or f"iaco-can-hub-{os.getpid()}-{next(_hub_ids)}"
        super().__init__(host, port, interface="virtual", channel=self.channel,
                         ignore_config=True, receive_own_messages=False)
        self.RequestHandlerClass = _HubHandler
        self._thread: threading.Thread | None = None

    @property
    def host(self) -> str:
        return self.server_address[0]

    @property
    def port(self) -> int:
        return self.server_address[1]

    @property
    def url(self) -> str:
        """The CanLink string for this hub."""
        return f"can:remote:{self.host}:{self.port}"

    def start(self) -> "CanHub":
        """Serve in a daemon thread."""
        self._thread = threading.Thread(target=self.serve_forever, kwargs={"poll_interval": 0.1},
                                        name=f"can-hub-{self.port}", daemon=True)
        self._thread.start()
        return self

    def close(self) -> None:
        """Stop serving and drop every client connection."""
        if self._thread is not None:
            self.shutdown()
            self._thread.join(5)
            self._thread = None
        for proto in list(self.clients):
            proto.running = False
            try:
                proto.terminate(ConnectionAbortedError("hub closed"))
            except OSError:
                pass
        self.server_close()

    def __enter__(self) -> "CanHub":
        return self.start() if self._thread is None else self

    def __exit__(self, *exc) -> None:
        self.close()


def serve(host: str = "127.0.0.1", port: int = DEFAULT_PORT, channel: str | None = None) -> None:
    """Run a hub in the foreground until SIGINT/SIGTERM."""
    hub = CanHub(host, port, channel)
    stop = threading.Event()

    def _stop(*_):
        stop.set()

    signal.signal(signal.SIGTERM, _stop)
    signal.signal(signal.SIGINT, _stop)
    hub.start()
    print(f"can_hub listening: {hub.url}", flush=True)
    try:
        stop.wait()
    finally:
        hub.close()


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser("python -m firmware_iface.can_hub", description=__doc__.splitlines()[0])
    ap.add_argument("--host", default="127.0.0.1", help="loopback address to bind (default 127.0.0.1)")
    ap.add_argument("--port", type=int, default=DEFAULT_PORT, help=f"TCP port (default {DEFAULT_PORT}; 0 = any)")
    ap.add_argument("--channel", default=None, help="name of the backing virtual bus")
    args = ap.parse_args(argv)
    logging.basicConfig(level=logging.WARNING)
    try:
        serve(args.host, args.port, args.channel)
    except ValueError as exc:
        print(f"can_hub: {exc}", file=sys.stderr)
        return 2
    return 0


if __name__ == "__main__":
    sys.exit(main())
