"""The NMEA server of ``pfnav live --nmea-out tcp://HOST:PORT``: pfnav listens, every
client that connects (RTKLIB's ``str2str``/``rtknavi``, QGIS, gpsd, an autopilot) gets the
sentences from then on. pygnssutils' socket server does the serving (a queue per client,
a thread per connection); a client that goes away is dropped without touching the rest."""

from __future__ import annotations

import queue
import socket
import threading
import time

from pfnav.io.tables import InputError


class NmeaServer:
    """Serve lines to every client of ``host:port`` (port 0: the system picks one, for
    tests: :attr:`port`)."""

    def __init__(self, host: str, port: int, max_clients: int = 16, say=None) -> None:
        from pygnssutils.socket_server import ClientHandler, SocketServer

        self.q: queue.Queue = queue.Queue()
        self.say = say  # told of each client that comes and goes (stderr)
        self.sockets: set = set()  # the clients' connections, closed when the run ends
        server = self

        class Handler(ClientHandler):
            def setup(self, *args, **kwargs):
                server.sockets.add(self.request)
                super().setup(*args, **kwargs)

            def finish(self, *args, **kwargs):
                server.sockets.discard(self.request)
                super().finish(*args, **kwargs)

        try:
            # pygnssutils tells its app of each client (notify_client): this object
            self.srv = SocketServer(self, 0, max_clients, self.q, (host, port), Handler)
        except OSError as e:
            raise InputError(f"--nmea-out tcp://{host}:{port}: cannot listen there ({e})") from None
        self.thread = threading.Thread(target=self.srv.serve_forever, daemon=True)
        self.thread.start()
        self.sent = 0

    def notify_client(self, address: tuple, status: int) -> None:
        """pygnssutils' call when a client connects (1), leaves (0) or is turned away (2)."""
        from pygnssutils.globals import CONNECTED, DISCONNECTED, MAXCONNECTION

        if self.say is not None:
            what = {DISCONNECTED: "left", CONNECTED: "connected",
                    MAXCONNECTION: "turned away (too many clients)"}  # fmt: skip
            self.say(f"NMEA client {address[0]}:{address[1]} {what.get(status, status)}")

    @property
    def port(self) -> int:
        return int(self.srv.server_address[1])

    @property
    def clients(self) -> int:
        return sum(c["client"] is not None for c in self.srv.clientqueues)

    def send(self, lines: list[str]) -> None:
        """One epoch's sentences, CR LF after each (NMEA 0183)."""
        self.q.put("".join(s + "\r\n" for s in lines).encode("ascii"))
        self.sent += 1

    def close(self, flush_s: float = 2.0) -> None:
        """Stop serving once what was sent has gone out to the clients (at most ``flush_s``
        seconds: a client that stopped reading does not hold pfnav up)."""
        deadline = time.monotonic() + flush_s
        while time.monotonic() < deadline and (
            self.q.qsize()
            or any(c["queue"].qsize() for c in self.srv.clientqueues if c["client"] is not None)
        ):
            time.sleep(0.01)
        time.sleep(0.05)  # the last write's flush
        for sock in list(self.sockets):  # the clients learn the stream has ended (EOF)
            try:
                sock.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
        self.srv.shutdown()
        self.srv.server_close()
        self.q.put(None)  # wakes its queue's reader, which then sees the stop
