"""Helpers shared by the serve tests: a real `etts serve` process on loopback."""

from __future__ import annotations

import os
import socket
import subprocess
import sys
import time
import urllib.error
import urllib.request


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def start_server(args: list[str], port: int, timeout_s: float, poll_s: float = 0.1,
                 stdout: int | None = subprocess.PIPE) -> subprocess.Popen:
    """`etts serve ARGS --port PORT` as a subprocess, returned once /healthz answers (fails the
    test with the server's stderr if it exits or does not answer within `timeout_s`)."""
    proc = subprocess.Popen(
        [sys.executable, "-m", "etts.cli", "serve", *args, "--port", str(port)],
        stdout=stdout, stderr=subprocess.PIPE, text=True, env={**os.environ, "ETTS_API_KEY": ""},
    )
    deadline = time.monotonic() + timeout_s
    while True:
        try:
            with urllib.request.urlopen(f"http://127.0.0.1:{port}/healthz", timeout=1):
                return proc
        except (urllib.error.URLError, ConnectionError):
            assert proc.poll() is None and time.monotonic() < deadline, proc.stderr.read() if proc.stderr else ""
            time.sleep(poll_s)
