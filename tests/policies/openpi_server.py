"""A real websocket server on loopback speaking openpi's policy protocol, for the `openpi` adapter.

Frames as in openpi's `serving/websocket_policy_server.py`: on connect the server sends its
metadata (msgpack-numpy); then each binary frame is an observation dict, answered by a dict with
`actions` (an (H, D) float array) and `server_timing`; on a policy error it sends the traceback as
a text frame and closes with code 1011 (internal error). The policy behind it is a stand-in that
samples actions with its own generator (as π0's flow-matching noise is server-side) and records
every observation it received.
"""

from __future__ import annotations

import threading
import time
import traceback
from typing import Any

import numpy as np
from openpi_client import msgpack_numpy
from websockets.sync.server import ServerConnection, serve


class NoisyChunkPolicy:
    """Returns an (H, D) chunk: the prompt's length in dim 0, Gaussian noise elsewhere."""

    def __init__(self, horizon: int = 4, dim: int = 7, seed: int = 0) -> None:
        self.horizon, self.dim = horizon, dim
        self.rng = np.random.default_rng(seed)
        self.received: list[dict[str, Any]] = []

    def infer(self, obs: dict[str, Any]) -> dict[str, Any]:
        self.received.append(obs)
        actions = self.rng.normal(size=(self.horizon, self.dim))
        actions[:, 0] = len(obs["prompt"])  # KeyError without a prompt: exercises the error frame
        return {"actions": actions}


class LoopbackServer:
    """Serves `policy` on 127.0.0.1 in a background thread (context manager)."""

    def __init__(self, policy: Any, metadata: dict[str, Any] | None = None) -> None:
        self.policy = policy
        self.metadata = metadata or {}
        self._server = serve(self._handler, "127.0.0.1", 0, compression=None, max_size=None)
        self.port = int(self._server.socket.getsockname()[1])
        self._thread = threading.Thread(target=self._server.serve_forever, daemon=True)

    def __enter__(self) -> LoopbackServer:
        self._thread.start()
        return self

    def __exit__(self, *exc: Any) -> None:
        self._server.shutdown()
        self._thread.join(timeout=5)

    def _handler(self, ws: ServerConnection) -> None:
        packer = msgpack_numpy.Packer()
        ws.send(packer.pack(self.metadata))
        while True:
            try:
                obs = msgpack_numpy.unpackb(ws.recv())
            except Exception:  # the client went away
                return
            try:
                start = time.monotonic()
                action = self.policy.infer(obs)
                action["server_timing"] = {"infer_ms": (time.monotonic() - start) * 1000}
            except Exception:
                ws.send(traceback.format_exc())
                ws.close(code=1011, reason="Internal server error. Traceback included in previous frame.")
                return
            ws.send(packer.pack(action))
