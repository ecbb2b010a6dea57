"""The bridge's MAVLink side: the byte transports that ground stations connect to (no MAVLink here).

``tcpin:HOST:PORT`` is served here, to any number of ground stations at once (pymavlink's own ``tcpin`` accepts
one connection: a second ground station connected and never got a byte).  Every other connection string
(``udpout:``, ``udpin:``, ``tcp:``, serial) is pymavlink's, through :class:`PymavlinkLink`.

Every client gets every frame: the drones' sequence numbers are one run per (system, component), and a client
that saw only its own answers would count the others' as lost frames.  A client that does not read what it is
sent is dropped once its backlog passes BACKLOG_BYTES, so it cannot stall the bridge or the others.
"""

from __future__ import annotations

import errno
import socket

# One read takes what the link has, up to this: pymavlink's recv() would otherwise ask its own parser how
# many bytes it needs, and that parser is not fed here (a TCP read would then be one byte).
RECV_BYTES = 65536
# A TCP client's unsent bytes before it is dropped: some 8 s of a 250-drone swarm's telemetry at 2 Hz.
BACKLOG_BYTES = 4 << 20
LISTEN_BACKLOG = 16  # connections the kernel queues before the bridge accepts them
TCPIN = "tcpin:"

# The bridge's defaults, here with no imports, so that the CLI can name them in its flags without loading numpy
# or zenoh (the agent command pins BLAS threads before numpy loads).
DEFAULT_OUT = "udpout:127.0.0.1:14550"  # where a ground station listens by default (QGroundControl's port)
DEFAULT_RATE_HZ = 2.0  # telemetry intervals per second


class PymavlinkLink:
    """One pymavlink connection (UDP, TCP client, serial) as one client, id 0."""

    def __init__(self, conn) -> None:
        from pymavlink import mavutil

        self.conn = conn
        self.clients = {0: conn}
        # TCP and serial deliver a byte stream, UDP whole datagrams
        self.stream = not isinstance(conn, (mavutil.mavudp, mavutil.mavmcast))

    def poll(self) -> list[tuple[int, bytes]]:
        data = self.conn.recv(RECV_BYTES)
        return [(0, data)] if data else []

    def write(self, data: bytes) -> None:
        self.conn.write(data)

    def stats(self) -> dict:
        return {}

    def close(self) -> None:
        self.conn.close()


class TcpServer:
    """``tcpin:HOST:PORT``: every connected ground station gets every write, and each one's bytes are read
    apart (:meth:`poll` tells whose they are).  Non-blocking throughout: the bridge's loop never waits here."""

    stream = True

    def __init__(self, host: str, port: int) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.sock.bind((host, port))
        self.sock.listen(LISTEN_BACKLOG)
        self.sock.setblocking(False)
        self.clients: dict[int, socket.socket] = {}
        self.backlog: dict[int, bytearray] = {}
        self.next_id = 1
        self.accepted = 0
        self.dropped_slow = 0

    def _accept(self) -> None:
        while True:
            try:
                conn, _ = self.sock.accept()
            except (BlockingIOError, InterruptedError):
                return
            conn.setblocking(False)
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self.clients[self.next_id] = conn
            self.backlog[self.next_id] = bytearray()
            self.next_id += 1
            self.accepted += 1

    def _drop(self, client: int) -> None:
        self.clients.pop(client).close()
        del self.backlog[client]

    def poll(self) -> list[tuple[int, bytes]]:
        """New connections accepted; (client, bytes) of each that sent some; the ones that left, closed."""
        self._accept()
        got = []
        for client, conn in list(self.clients.items()):
            try:
                data = conn.recv(RECV_BYTES)
            except (BlockingIOError, InterruptedError):
                continue
            except OSError:
                data = b""
            if data:
                got.append((client, data))
            else:  # an orderly close, or a reset
                self._drop(client)
        self._flush()
        return got

    def write(self, data: bytes) -> None:
        """``data`` to every client accepted so far (:meth:`poll` accepts, every loop turn of the bridge)."""
        for out in self.backlog.values():
            out += data
        self._flush()

    def _flush(self) -> None:
        for client, conn in list(self.clients.items()):
            out = self.backlog[client]
            if not out:
                continue
            try:
                sent = conn.send(out)
            except (BlockingIOError, InterruptedError):
                sent = 0
            except OSError as err:
                if err.errno not in (errno.EPIPE, errno.ECONNRESET):
                    raise
                self._drop(client)
                continue
            del out[:sent]
            if len(out) > BACKLOG_BYTES:
                self.dropped_slow += 1
                self._drop(client)

    def stats(self) -> dict:
        return {"clients": len(self.clients), "clients_accepted": self.accepted,
                "clients_dropped_slow": self.dropped_slow}

    def close(self) -> None:
        self._flush()  # what can still go without waiting
        for client in list(self.clients):
            self._drop(client)
        self.sock.close()


def open_link(url: str, source_system: int, source_component: int):
    """The link of a connection string: :class:`TcpServer` for ``tcpin:HOST:PORT``, else pymavlink's."""
    if url.startswith(TCPIN):
        host, _, port = url[len(TCPIN):].rpartition(":")
        return TcpServer(host or "0.0.0.0", int(port))
    from pymavlink import mavutil

    return PymavlinkLink(mavutil.mavlink_connection(url, source_system=source_system,
                                                    source_component=source_component))
