"""A line-based SCPI server on 127.0.0.1, shared by the simulated generator and meter.

Subclasses implement :meth:`handle` (one received line in, the replies to its queries out).
:meth:`refuse` models an instrument that drops its connections and refuses new ones for a while
(a reboot, a network glitch): the listening socket is closed and reopened on the same port.
"""

from __future__ import annotations

import socket
import threading
import time


class ScpiServer:
    """Serve SCPI lines over TCP on 127.0.0.1; ``address`` is the VISA resource string."""

    def __init__(self, name: str) -> None:
        self._name = name
        self._srv = self._listen(0)
        self.port = self._srv.getsockname()[1]
        self.address = f"TCPIP0::127.0.0.1::{self.port}::SOCKET"
        self._stop = threading.Event()
        self._conns: list[socket.socket] = []
        self._refuse_until = 0.0
        self._srv_lock = threading.Lock()
        self._thread = threading.Thread(target=self._accept, name=name, daemon=True)
        self._thread.start()

    @staticmethod
    def _listen(port: int) -> socket.socket:
        s = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        s.bind(("127.0.0.1", port))
        s.listen(4)
        s.settimeout(0.05)
        return s

    def handle(self, line: str) -> list[str]:  # pragma: no cover - abstract
        raise NotImplementedError

    def should_drop(self) -> bool:
        """A subclass's fault injection: drop the connection now."""
        return False

    # ---- lifecycle ----
    def close(self) -> None:
        self._stop.set()
        self._drop_all()
        with self._srv_lock:
            try:
                self._srv.close()
            except OSError:
                pass
        self._thread.join(timeout=2)

    def __enter__(self):
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def refuse(self, seconds: float) -> None:
        """Drop every connection and refuse new ones (connection refused) for ``seconds``."""
        with self._srv_lock:
            self._refuse_until = time.monotonic() + seconds
            try:
                self._srv.close()
            except OSError:
                pass
        self._drop_all()

    def _drop_all(self) -> None:
        for c in list(self._conns):
            try:
                c.shutdown(socket.SHUT_RDWR)
            except OSError:
                pass
            try:
                c.close()
            except OSError:
                pass
        self._conns.clear()

    # ---- serving ----
    def _accept(self) -> None:
        while not self._stop.is_set():
            if self._refuse_until:
                if time.monotonic() < self._refuse_until:
                    time.sleep(0.005)
                    continue
                with self._srv_lock:
                    self._srv = self._listen(self.port)
                    self._refuse_until = 0.0
            try:
                conn, _ = self._srv.accept()
            except (socket.timeout, OSError):
                if self._refuse_until == 0.0 and self._srv.fileno() < 0 and not self._stop.is_set():
                    time.sleep(0.005)
                continue
            conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._conns.append(conn)
            threading.Thread(target=self._serve, args=(conn,), daemon=True).start()

    def _serve(self, conn: socket.socket) -> None:
        buf = b""
        conn.settimeout(0.1)
        while not self._stop.is_set():
            if self.should_drop():
                conn.close()
                return
            try:
                data = conn.recv(65536)
            except socket.timeout:
                continue
            except OSError:
                return
            if not data:
                return
            if hasattr(socket, "TCP_QUICKACK"):  # ack at once, or the client's Nagle waits 40 ms
                try:
                    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_QUICKACK, 1)
                except OSError:
                    pass
            buf += data
            while b"\n" in buf:
                line, buf = buf.split(b"\n", 1)
                for reply in self.handle(line.decode("ascii", "replace").strip()):
                    try:
                        conn.sendall(reply.encode() + b"\n")
                    except OSError:
                        return
