"""The websocket policy server, speaking openpi's protocol (`openpi_client.WebsocketClientPolicy`).

Protocol, as in openpi's `WebsocketPolicyServer`: on connect the server sends one binary msgpack
frame with its metadata; then each binary request frame (an observation dict) gets one binary
reply (`{"actions": ..., "server_timing": {"infer_ms", "prev_total_ms"}}`, plus `queue_ms` and our `etts`
summary). Errors are text frames (the client raises `RuntimeError` on a `str`); `GET /healthz`
answers 200 `OK`. Additions, all optional for clients:

- control frames `{"__ctrl__": "reset", "seed": 3}` -> `{"__ack__": "reset", ...}` (openpi's
  client has no reset message; `client.infer({...})` sends this one unchanged); `episode_start`
  (alias of reset) and `episode_end` as in openpi forks that use `__ctrl__`; for clients that
  send none, episode boundaries are detected (`Session`);
- replies hold at least the embodiment's `action_chunk` actions (`Session.infer`);
- `Authorization: Api-Key <key>` checked when an API key is set (the header openpi's client sends);
- bounded frame size, a client limit, and inference in one worker thread, so a slow or stuck
  client never blocks other connections' handshakes, health checks or error replies;
- an idle timeout: a connection that sends no complete request for `idle_timeout` seconds (300
  by default) is closed (1000, "idle ..."), so idle or slow clients cannot hold every client slot.

A bad request (undecodable frame, missing or mis-shaped keys) gets an error frame and the
connection stays usable; an exception inside the policy gets the traceback and the connection is
closed with 1011 (openpi's behaviour). Nothing a client sends stops the server.
"""

from __future__ import annotations

import asyncio
import concurrent.futures
import http
import logging
import math
import threading
import time
import traceback
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any

import numpy as np
import websockets
from websockets.asyncio.server import Request, Response, ServerConnection, serve
from websockets.frames import CloseCode

from etts.serve.access import check_exposure, key_matches
from etts.serve.codec import FrameError, pack, unpack
from etts.serve.mapping import ObservationError, ObsMapping
from etts.serve.session import Session, SteppablePolicy

log = logging.getLogger("etts.serve")
CONTROL_KEY = "__ctrl__"


class BadRequest(ValueError):
    """A request the server answers with an error frame, keeping the connection open."""


@dataclass
class ServerOptions:
    """Network settings of the server.

    Attributes:
        host: bind address; anything but loopback requires `api_key`.
        port: TCP port (0: any free port).
        api_key: required `Authorization: Api-Key <key>` header value, or None (loopback only).
        max_message_bytes: largest accepted frame; bigger ones close that connection (1009).
        max_clients: connections served at once; more get HTTP 503.
        open_timeout: seconds a client may take to complete the handshake.
        idle_timeout: seconds a connection may wait between requests (or take to send one) before
            it is closed; 0 never closes one.
        close_timeout: seconds a closed connection waits for the client's close frame before its
            socket is dropped (a client stuck mid-frame never sends one).
    """

    host: str = "127.0.0.1"
    port: int = 8000
    api_key: str | None = None
    max_message_bytes: int = 16 * 2**20
    max_clients: int = 8
    open_timeout: float = 10.0
    idle_timeout: float = 300.0
    close_timeout: float = 10.0

    def check(self) -> None:
        check_exposure(self.host, self.api_key, "the robot policy")
        if self.max_message_bytes < 1024 or self.max_clients < 1:
            raise ValueError("max_message_bytes must be >= 1024 and max_clients >= 1")
        if not 0 <= self.port <= 65535:
            raise ValueError(f"port must be in [0, 65535], got {self.port}")
        if not (math.isfinite(self.idle_timeout) and self.idle_timeout >= 0):
            raise ValueError(f"idle_timeout must be a finite number of seconds >= 0, got {self.idle_timeout}")


class PolicyServer:
    """Serves one policy config to websocket clients, one `Session` per connection.

    Args:
        make_policy: returns a fresh per-connection policy sharing the loaded models.
        mapping: the embodiment's observation mapping.
        metadata: sent to each client on connect (plain data).
        options: network settings.
    """

    def __init__(
        self,
        make_policy: Callable[[], SteppablePolicy],
        mapping: ObsMapping,
        metadata: dict[str, Any] | None = None,
        options: ServerOptions | None = None,
    ) -> None:
        self.options = options or ServerOptions()
        self.options.check()
        self.make_policy = make_policy
        self.mapping = mapping
        self.metadata = dict(metadata or {})
        self.active = 0
        self.served = 0
        # One worker: inference (and resets, which touch shared policy state) is serialised.
        self._worker = concurrent.futures.ThreadPoolExecutor(max_workers=1, thread_name_prefix="etts-infer")
        self._metadata_frame = pack(self.metadata)

    # ------------------------------------------------------------------ HTTP side
    def _process_request(self, connection: ServerConnection, request: Request) -> Response | None:
        if request.path == "/healthz":
            return connection.respond(http.HTTPStatus.OK, "OK\n")
        key = self.options.api_key
        if key:
            got = request.headers.get("Authorization", "")
            if not key_matches(got, "Api-Key", key):
                return connection.respond(http.HTTPStatus.UNAUTHORIZED, "missing or wrong 'Authorization: Api-Key <key>'\n")
        if self.active >= self.options.max_clients:
            return connection.respond(http.HTTPStatus.SERVICE_UNAVAILABLE, "too many clients\n")
        return None

    # ------------------------------------------------------------------ websocket side
    async def _run(self, fn: Callable[..., Any], *args: Any) -> Any:
        return await asyncio.get_running_loop().run_in_executor(self._worker, fn, *args)

    async def _control(self, session: Session, frame: dict[str, Any]) -> dict[str, Any]:
        cmd = frame[CONTROL_KEY]
        if cmd in ("reset", "episode_start"):
            seed = frame.get("seed")
            if seed is not None and (isinstance(seed, bool) or not isinstance(seed, int | np.integer) or seed < 0):
                raise BadRequest(f"reset seed must be a non-negative int or absent, got {seed!r}")
            ack: dict[str, Any] = await self._run(session.reset, None if seed is None else int(seed))
            if cmd == "episode_start":
                ack["__ack__"] = "episode_start"
            return ack
        if cmd == "episode_end":
            return {"__ack__": "episode_end", "steps": session.steps}
        raise BadRequest(f"unknown control {cmd!r} (known: reset, episode_start, episode_end)")

    def _step(self, session: Session, frame: Any, queued: float) -> dict[str, Any]:
        t0 = time.monotonic()
        if session.episodes == 0:  # a connection starts an episode with the config's seed
            session.reset(None, by_client=False)
        obs = session.observe(frame)  # mapping runs on the worker too: the event loop stays free
        if session.new_episode:
            log.info("new episode %d (%s) after %d steps", session.episodes, session.new_episode, session.last_steps)
        reply = session.infer(obs)
        reply["server_timing"] = {"infer_ms": (time.monotonic() - t0) * 1e3, "queue_ms": (t0 - queued) * 1e3}
        return reply

    async def _answer(self, session: Session, message: str | bytes) -> dict[str, Any]:
        if isinstance(message, str):
            raise BadRequest("expected binary msgpack frames (openpi_client.msgpack_numpy), got a text frame")
        try:
            frame = unpack(message)
        except FrameError as e:
            raise BadRequest(f"malformed frame: {e}") from None
        if not isinstance(frame, dict):
            raise BadRequest(f"a request must be a dict, got {type(frame).__name__}")
        if CONTROL_KEY in frame:
            return await self._control(session, frame)
        reply: dict[str, Any] = await self._run(self._step, session, frame, time.monotonic())
        return reply

    async def _handler(self, ws: ServerConnection) -> None:
        self.active += 1
        self.served += 1
        peer = ws.remote_address
        log.info("client %s connected (%d active)", peer, self.active)
        try:
            session = Session(self.make_policy(), self.mapping)
            await ws.send(self._metadata_frame)  # before any worker call: never waits on inference
            await self._serve_session(ws, session)
        except websockets.ConnectionClosed:
            pass
        finally:
            self.active -= 1
            log.info("client %s disconnected (%d active)", peer, self.active)

    async def _serve_session(self, ws: ServerConnection, session: Session) -> None:
        prev_total: float | None = None
        idle = self.options.idle_timeout or None
        while True:
            try:
                message = await asyncio.wait_for(ws.recv(), idle)
            except asyncio.TimeoutError:  # the builtin TimeoutError from Python 3.11
                log.info("client %s idle for %g s: closing", ws.remote_address, idle)
                await ws.close(CloseCode.NORMAL_CLOSURE, f"idle for {idle:g} s (etts serve --idle-timeout); reconnect")
                return
            start = time.monotonic()
            try:
                reply = await self._answer(session, message)
                if prev_total is not None and "server_timing" in reply:
                    reply["server_timing"]["prev_total_ms"] = prev_total * 1e3
                data = pack(reply)
            except (BadRequest, ObservationError) as e:
                await ws.send(f"etts serve: {type(e).__name__}: {e}")
                continue
            except Exception:
                log.exception("policy error for client %s", ws.remote_address)
                await ws.send(traceback.format_exc())
                await ws.close(CloseCode.INTERNAL_ERROR, "policy error; traceback in the previous frame")
                return
            await ws.send(data)
            prev_total = time.monotonic() - start

    async def serve(self, started: Callable[[int], None] | None = None, stop: asyncio.Future | None = None) -> None:
        """Serves until `stop` resolves (forever when None); `started(port)` runs once bound."""
        o = self.options
        async with serve(
            self._handler, o.host, o.port, compression=None, max_size=o.max_message_bytes, max_queue=4,
            process_request=self._process_request, open_timeout=o.open_timeout, close_timeout=o.close_timeout,
        ) as server:
            port = int(next(iter(server.sockets)).getsockname()[1])
            log.info("serving on ws://%s:%d (health: /healthz)", o.host, port)
            if started is not None:
                started(port)
            await (stop if stop is not None else asyncio.get_running_loop().create_future())

    def close(self) -> None:
        self._worker.shutdown(wait=False, cancel_futures=True)


class ServerThread:
    """Runs a `PolicyServer` on its own event loop in a daemon thread (tests, benchmarks).

    Use as a context manager; `port` and `url` are set once it listens.
    """

    def __init__(self, server: PolicyServer) -> None:
        self.server = server
        self.port = 0
        self._ready = threading.Event()
        self._loop: asyncio.AbstractEventLoop | None = None
        self._stop: asyncio.Future | None = None
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._main, name="etts-serve", daemon=True)

    @property
    def url(self) -> str:
        return f"ws://{self.server.options.host}:{self.port}"

    def _main(self) -> None:
        async def run() -> None:
            self._loop = asyncio.get_running_loop()
            self._stop = self._loop.create_future()
            await self.server.serve(started=self._started, stop=self._stop)

        try:
            asyncio.run(run())
        except BaseException as e:
            self._error = e
            self._ready.set()

    def _started(self, port: int) -> None:
        self.port = port
        self._ready.set()

    def start(self, timeout: float = 10.0) -> ServerThread:
        self._thread.start()
        if not self._ready.wait(timeout) or self._error is not None:
            raise RuntimeError(f"the server did not start: {self._error!r}")
        return self

    def stop(self) -> None:
        stop = self._stop
        if self._loop is not None and stop is not None and not self._loop.is_closed():
            self._loop.call_soon_threadsafe(lambda: None if stop.done() else stop.set_result(None))
        self._thread.join(timeout=10)
        self.server.close()

    def __enter__(self) -> ServerThread:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()
