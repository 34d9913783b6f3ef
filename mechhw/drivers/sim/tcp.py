"""A localhost TCP listener bridged to a simulator's pty, for the ``socket://`` transport.

``TcpBridge(pty_path, port)`` opens the pty as a client would (raw, through pyserial) and
listens on ``127.0.0.1:port``; one client at a time, bytes copied both ways by one thread
until ``close()``. A client that disconnects frees the listener for the next one.
"""

from __future__ import annotations

import selectors
import socket
import threading

from mechhw.errors import PortLost


class TcpBridge:
    """Bridge ``pty_path`` to ``127.0.0.1:port`` (``port`` 0: any free port, see ``.port``)."""

    def __init__(self, pty_path: str, port: int, baud: int = 1_000_000):
        import serial

        try:
            self._ser = serial.serial_for_url(pty_path, baudrate=baud, timeout=0)
        except Exception as e:
            raise PortLost("tcp-bridge", f"cannot open {pty_path}: {e}") from e
        self._srv = socket.socket(socket.AF_INET, socket.SOCK_STREAM)
        self._srv.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        try:
            self._srv.bind(("127.0.0.1", int(port)))
        except OSError as e:
            self._ser.close()
            self._srv.close()
            raise PortLost("tcp-bridge", f"cannot listen on 127.0.0.1:{port}: {e.strerror}") from e
        self._srv.listen(1)
        self.port = self._srv.getsockname()[1]
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._loop, name="mechhw-tcp-bridge", daemon=True)
        self._thread.start()

    @property
    def url(self) -> str:
        return f"socket://127.0.0.1:{self.port}"

    def _loop(self) -> None:
        sel = selectors.DefaultSelector()
        sel.register(self._srv, selectors.EVENT_READ, "accept")
        sel.register(self._ser.fileno(), selectors.EVENT_READ, "pty")
        client = None
        while not self._stop.is_set():
            for key, _ in sel.select(timeout=0.05):
                if key.data == "accept":
                    conn, _ = self._srv.accept()
                    if client is not None:
                        conn.close()  # one client at a time
                        continue
                    conn.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
                    client = conn
                    sel.register(client, selectors.EVENT_READ, "client")
                elif key.data == "pty":
                    data = self._ser.read(4096)
                    if data and client is not None:
                        try:
                            client.sendall(data)
                        except OSError:
                            pass
                elif key.data == "client":
                    try:
                        data = client.recv(4096)
                    except OSError:
                        data = b""
                    if not data:
                        sel.unregister(client)
                        client.close()
                        client = None
                    else:
                        self._ser.write(data)
        if client is not None:
            client.close()
        sel.close()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        self._srv.close()
        self._ser.close()

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()
        return False
