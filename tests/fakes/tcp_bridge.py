"""A TCP server on localhost that forwards bytes to and from a serial port (a simulator's pty).

``TcpBridge(pty_path)`` listens on ``127.0.0.1`` at a free port; ``url`` is the pyserial
URL a driver opens (``socket://127.0.0.1:PORT``). One client at a time; bytes are passed
unchanged both ways, so the device behind the pty is reached exactly as over a remote
serial adapter.
"""

from __future__ import annotations

import os
import select
import socket
import threading
import tty


class TcpBridge:
    def __init__(self, pty_path: str):
        self.fd = os.open(pty_path, os.O_RDWR | os.O_NOCTTY | os.O_NONBLOCK)
        tty.setraw(self.fd)
        self.server = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self.server.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        self.server.bind(("127.0.0.1", 0))
        self.server.listen(1)
        self.port = self.server.getsockname()[1]
        self.url = f"socket://127.0.0.1:{self.port}"
        self.clients = 0
        self.bytes_up = 0
        self.bytes_down = 0
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="tcp-bridge", daemon=True)
        self._thread.start()

    def _loop(self) -> None:
        conn = None
        while not self._stop.is_set():
            rd = [self.server, self.fd] + ([conn] if conn is not None else [])
            r, _, _ = select.select(rd, [], [], 0.05)
            if self.server in r:
                if conn is not None:
                    conn.close()
                conn, _ = self.server.accept()
                conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                self.clients += 1
            if conn is not None and conn in r:
                data = conn.recv(4096)
                if not data:  # the client closed
                    conn.close()
                    conn = None
                else:
                    os.write(self.fd, data)
                    self.bytes_up += len(data)
            if self.fd in r:
                try:
                    data = os.read(self.fd, 4096)
                except (BlockingIOError, OSError):
                    data = b""
                if data and conn is not None:
                    conn.sendall(data)
                    self.bytes_down += len(data)
        if conn is not None:
            conn.close()

    def close(self) -> None:
        if self._stop.is_set():
            return
        self._stop.set()
        self._thread.join(timeout=2.0)
        self.server.close()
        os.close(self.fd)

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
