"""Alert targets on 127.0.0.1 for the alert tests: a webhook receiver that records every
POST (Python's http.server), and a server that trickles one byte a second for ever."""

from __future__ import annotations

import http.server
import json
import socket
import threading
import time
from typing import Any


class Hooks:
    """A local webhook receiver: every POST's path, headers and JSON body."""

    def __init__(self) -> None:
        self.posts: list[dict[str, Any]] = []
        received = self.posts

        class Handler(http.server.BaseHTTPRequestHandler):
            def do_POST(self) -> None:
                body = self.rfile.read(int(self.headers["Content-Length"]))
                received.append(
                    {
                        "path": self.path,
                        "type": self.headers["Content-Type"],
                        "json": json.loads(body),
                    }
                )
                self.send_response(200)
                self.end_headers()
                self.wfile.write(b"ok")

            def log_message(self, *args: Any) -> None:
                pass

        self.server = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
        self.url = f"http://127.0.0.1:{self.server.server_address[1]}/hook"
        threading.Thread(target=self.server.serve_forever, daemon=True).start()

    def wait(self, n: int, timeout: float = 60) -> list[dict[str, Any]]:
        t_end = time.monotonic() + timeout
        while len(self.posts) < n and time.monotonic() < t_end:
            time.sleep(0.05)
        return self.posts


class Trickler:
    """Accepts connections and answers each with one byte per second, for ever: an HTTP
    status line or an SMTP greeting that never ends."""

    def __init__(self) -> None:
        self.server = socket.create_server(("127.0.0.1", 0))
        self.port = int(self.server.getsockname()[1])
        self.connections = 0
        self._stop = threading.Event()
        threading.Thread(target=self._accept, daemon=True).start()

    def _accept(self) -> None:
        while not self._stop.is_set():
            try:
                conn, _ = self.server.accept()
            except OSError:
                return
            self.connections += 1
            threading.Thread(target=self._trickle, args=(conn,), daemon=True).start()

    def _trickle(self, conn: socket.socket) -> None:
        with conn:
            while not self._stop.wait(1.0):
                try:
                    conn.sendall(b"2")  # "2..." is how both a 200 and a 220 begin
                except OSError:
                    return

    def close(self) -> None:
        self._stop.set()
        self.server.close()


def stuck_alerts(kind: str, port: int, timeout_s: float) -> str:
    target = (
        f"  webhook: [http://127.0.0.1:{port}/hook]\n"
        if kind == "webhook"
        else f"  email: {{to: [night@lab.example], smtp_host: 127.0.0.1, smtp_port: {port}}}\n"
    )
    return f"alerts:\n{target}  timeout_s: {timeout_s}\n"
