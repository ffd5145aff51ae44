"""``EmbeddedServer``: a mien node serving ``create_app(settings)`` with exactly the
options ``mien serve`` uses, in a background thread of the calling process — for tests,
notebooks and programs that embed a node. It binds its socket first, so port 0 picks a
free port that is known before the app is built (links, Origin check), and a stopped
server starts again on the same port and data folder."""

from __future__ import annotations

import socket
import threading
import time
from dataclasses import dataclass, field
from typing import Self

import uvicorn
from fastapi import FastAPI

from mien_server.commands import uvicorn_config
from mien_server.settings import Settings


@dataclass
class EmbeddedServer:
    settings: Settings
    server: uvicorn.Server | None = None
    thread: threading.Thread | None = None
    sock: socket.socket | None = field(default=None, repr=False)

    @property
    def url(self) -> str:
        return f"http://{self.settings.host}:{self.settings.port}"

    def start(self, timeout: float = 20.0) -> Self:
        sock = socket.socket()
        sock.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
        sock.bind((self.settings.host, self.settings.port))
        sock.listen(128)
        self.settings = self.settings.model_copy(update={"port": sock.getsockname()[1]})
        self.sock = sock
        self.server = uvicorn.Server(uvicorn_config(self.settings, log_level="warning"))
        # The app resolved the token secret (settings or data_dir/secret): keep its view.
        app = self.server.config.app
        if not isinstance(app, FastAPI):
            raise TypeError("uvicorn_config must serve mien's FastAPI app")
        self.settings = app.state.services.settings
        self.thread = threading.Thread(
            target=self.server.run,
            kwargs={"sockets": [sock]},
            daemon=True,
            name=f"uvicorn:{self.settings.port}",
        )
        self.thread.start()
        deadline = time.monotonic() + timeout
        while not self.server.started:
            if not self.thread.is_alive() or time.monotonic() > deadline:
                raise RuntimeError("uvicorn did not start")
            time.sleep(0.02)
        return self

    def stop(self) -> None:
        if self.server is not None and self.thread is not None:
            self.server.should_exit = True
            self.thread.join(15)
            if self.thread.is_alive():
                raise RuntimeError("uvicorn did not stop")
        if self.sock is not None:
            self.sock.close()
        self.server = self.thread = self.sock = None
