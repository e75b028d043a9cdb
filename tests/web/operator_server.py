"""``probescan serve`` started and stopped by the tests, on 127.0.0.1."""

from __future__ import annotations

import os
import queue
import re
import signal
import subprocess
import sys
import threading
import time

START_TIMEOUT_S = 240.0
"""The virtual probe's views are rendered when the server starts (about 25 s on a quiet
2-core machine): room for a busy one."""


class Server:
    """A ``probescan serve`` process on the virtual devices; ``url`` once it listens."""

    def __init__(self, session, rig_json, probe_json, *, port: int = 0, extra=()):
        argv = [sys.executable, "-m", "probescan.cli.main", "serve", "--session", str(session),
                "--rig", str(rig_json), "--probe", str(probe_json), "--cameras", "sim",
                "--trigger", "sim", "--host", "127.0.0.1", "--port", str(port), *extra]  # fmt: skip
        env = {**os.environ, "PYTHONUNBUFFERED": "1"}
        self.proc = subprocess.Popen(argv, stderr=subprocess.PIPE, stdout=subprocess.DEVNULL,
                                     text=True, env=env)  # fmt: skip
        self.lines: queue.Queue[str] = queue.Queue()
        self.stderr: list[str] = []
        threading.Thread(target=self._read, daemon=True).start()
        self.url = self._wait_url()
        self.port = int(re.search(r":(\d+)/", self.url).group(1))

    def _read(self) -> None:
        for line in self.proc.stderr:
            self.stderr.append(line)
            self.lines.put(line)

    def _wait_url(self) -> str:
        end = time.monotonic() + START_TIMEOUT_S
        while time.monotonic() < end:
            try:
                line = self.lines.get(timeout=0.5)
            except queue.Empty:
                if self.proc.poll() is not None:
                    break
                continue
            m = re.search(r"serving (http://\S+)", line)
            if m:
                return m.group(1)
        self.stop()
        raise RuntimeError("probescan serve did not start:\n" + "".join(self.stderr))

    def stop(self) -> int:
        """Ctrl-C, as an operator stops it; its exit status."""
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
            try:
                self.proc.wait(timeout=30)
            except subprocess.TimeoutExpired:
                self.proc.kill()
                self.proc.wait()
        return self.proc.returncode


class InProcessServer:
    """The operator's app served by uvicorn in a thread of the test's process, on
    127.0.0.1 and a free port (the test keeps a hand on the :class:`Operator`)."""

    def __init__(self, app):
        import socket

        import uvicorn

        self.sock = socket.socket()
        self.sock.bind(("127.0.0.1", 0))
        self.sock.listen(64)
        self.port = self.sock.getsockname()[1]
        self.url = f"http://127.0.0.1:{self.port}/"
        config = uvicorn.Config(app, log_level="warning", ws="websockets-sansio")
        self.server = uvicorn.Server(config)
        self.thread = threading.Thread(target=self.server.run, kwargs={"sockets": [self.sock]},
                                       daemon=True)  # fmt: skip
        self.thread.start()
        end = time.monotonic() + 60.0
        while not self.server.started:
            if time.monotonic() > end or not self.thread.is_alive():
                raise RuntimeError("the in-process server did not start")
            time.sleep(0.05)

    def stop(self) -> None:
        self.server.should_exit = True
        self.thread.join(timeout=30)
        self.sock.close()
