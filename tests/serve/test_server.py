"""The websocket server, driven by openpi's real `WebsocketClientPolicy` and raw websocket clients."""

from __future__ import annotations

import math
import signal
import socket
import threading
import time
import urllib.error
import urllib.request
from collections.abc import Iterator
from dataclasses import dataclass, field

import numpy as np
import pytest
import websockets
from openpi_client import msgpack_numpy
from openpi_client.websocket_client_policy import WebsocketClientPolicy
from websockets.sync.client import connect

from etts.engine.strategies import BaseConfig
from etts.engine.tts_policy import TTSPolicy
from etts.serve.build import build_server, default_mapping
from etts.serve.mapping import PRESETS, ObsMapping, to_frame
from etts.serve.server import PolicyServer, ServerOptions, ServerThread
from etts.spec.build import build_policy
from etts.spec.plan import RunConfig, episode_seeds, load_plan, select_arm
from etts.types import Observation, Prompt, Reasoning
from tests.serve.util import free_port, start_server

# openpi's client calls websockets' connect() outside a context manager (deprecated in websockets 14+).
pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used as a context manager:DeprecationWarning")

# ------------------------------------------------------------------ tabletop: the real engine


@pytest.fixture(scope="module")
def tabletop() -> Iterator[tuple[RunConfig, ObsMapping, ServerThread]]:
    arm, cfg = select_arm(load_plan("tabletop"), None)
    mapping = default_mapping(cfg, None)
    with ServerThread(build_server(cfg, arm, mapping, ServerOptions(port=0))) as th:
        yield cfg, mapping, th


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def test_openpi_client_gets_the_in_process_actions_for_the_same_seed(tabletop) -> None:
    cfg, mapping, th = tabletop
    env, local = cfg.env.build(), build_policy(cfg)
    client = WebsocketClientPolicy(th.url)
    spec = env.tasks()[0]
    modes = set()
    for ep, ctrl in enumerate(["reset", "episode_start"]):  # episode_start: the openpi-fork alias
        env_seed, pol_seed = episode_seeds(cfg.seed, 0, ep)
        obs = env.reset(spec.name, ep, env_seed)
        local.reset(pol_seed)
        ack = client.infer({"__ctrl__": ctrl, "seed": pol_seed})
        assert ack["__ack__"] == ctrl and ack["seed"] == pol_seed
        done, steps = False, 0
        while not done:
            reply = client.infer(to_frame(obs, mapping))
            rec = local.step(obs)
            assert reply["actions"].shape == (1, 3)
            np.testing.assert_array_equal(reply["actions"][0], rec.decision.action)
            s = reply["etts"]
            ex = rec.decision.candidates[rec.decision.executed]
            assert (s["mode"], s["batches"], s["step"]) == (rec.mode, rec.decision.batches, rec.step)
            assert s["num_candidates"] == len(rec.decision.candidates) == len(s["candidates"]["score"])
            assert _same(s["score"], ex.score) and s["reasoning"] == ex.pair.reasoning.text
            assert reply["server_timing"]["infer_ms"] >= 0
            modes.add(s["mode"])
            res = env.step(reply["actions"][0])
            obs, done, steps = res.observation, res.done, steps + 1
        assert steps > 5
    assert "base" in modes and modes & {"greedy", "explore", "fallback"}  # decision steps were served


def test_each_connection_starts_an_episode_with_the_config_seed(tabletop) -> None:
    cfg, mapping, th = tabletop
    env, local = cfg.env.build(), build_policy(cfg)
    for _ in range(2):
        obs = env.reset(env.tasks()[1].name, 0, 3)
        local.reset()
        client = WebsocketClientPolicy(th.url)
        for _ in range(6):
            action = client.infer(to_frame(obs, mapping))["actions"][0]
            np.testing.assert_array_equal(action, local.step(obs).decision.action)
            obs = env.step(action).observation


def test_metadata_on_connect_and_health_check(tabletop) -> None:
    cfg, _, th = tabletop
    meta = WebsocketClientPolicy(th.url).get_server_metadata()
    assert meta["server"] == "etts" and meta["arm"] == "etts"
    assert meta["strategy"]["type"] == "etts" and meta["strategy"]["epsilon"] == cfg.strategy.epsilon
    assert meta["models"]["policy"]["type"] == "tabletop_scripted"
    assert meta["models"]["action_verifier"]["type"] == "tabletop_oracle"
    assert meta["action_space"]["dim"] == 3 and meta["action_space"]["reply_key"] == "actions"
    assert meta["observation"]["privileged"] == "etts/privileged"
    with urllib.request.urlopen(f"http://127.0.0.1:{th.port}/healthz", timeout=5) as r:
        assert r.status == 200 and r.read() == b"OK\n"


# ------------------------------------------------------------------ a gated policy: our side of the protocol


@dataclass
class GatedPolicy:
    """A reasoning policy that blocks on prompt 'slow' until released and raises on 'boom'."""

    action_dim: int = 7
    reasoning_format: str = "text"
    started: threading.Event = field(default_factory=threading.Event)
    release: threading.Event = field(default_factory=threading.Event)

    def reset(self) -> None:
        pass

    def sample_reasoning(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[Reasoning]:
        if obs.instruction == "boom":
            raise RuntimeError("boom from the policy")
        if obs.instruction == "slow":
            self.started.set()
            assert self.release.wait(10), "test never released the policy"
        return [Reasoning(text="go")] * n

    def sample_actions(self, obs: Observation, prompt: Prompt, reasoning: Reasoning, n: int, rng: np.random.Generator) -> np.ndarray:
        return rng.normal(size=(n, self.action_dim))


def _gated_server(policy: GatedPolicy, **opts) -> ServerThread:
    options = ServerOptions(port=0, max_message_bytes=64 * 1024, **opts)
    return ServerThread(PolicyServer(lambda: TTSPolicy(policy, BaseConfig().build()), PRESETS["libero"], {"t": 1}, options))


@pytest.fixture
def gated() -> Iterator[tuple[GatedPolicy, ServerThread]]:
    policy = GatedPolicy()
    with _gated_server(policy) as th:
        yield policy, th
        policy.release.set()


def _frame(prompt: str = "pick", size: int = 32) -> dict:
    return {
        "observation/image": np.zeros((size, size, 3), np.uint8),
        "observation/state": np.zeros(8),
        "prompt": prompt,
    }


def _answers(url: str) -> None:
    client = WebsocketClientPolicy(url)
    assert client.infer(_frame())["actions"].shape == (5, 7)
    client._ws.close()  # the openpi client has no close()


def test_malformed_frames_get_error_frames_and_the_connection_keeps_working(gated) -> None:
    _, th = gated
    obj_array = msgpack_numpy.msgpack.packb(
        {"x": {b"__ndarray__": True, b"data": b"\0" * 8, b"dtype": "|O", b"shape": [1]}}
    )
    bad = [
        (b"\xc1\x00", "malformed frame"),
        ("a text frame", "text frame"),
        (msgpack_numpy.packb([1, 2]), "must be a dict"),
        (obj_array, "not allowed"),
        (msgpack_numpy.packb({"__ctrl__": "dance"}), "unknown control"),
        (msgpack_numpy.packb({"__ctrl__": "reset", "seed": -3}), "seed"),
        (msgpack_numpy.packb({**_frame(), "observation/state": np.zeros(3)}), "must have 8 values"),
    ]
    with connect(th.url, max_size=None) as ws:
        assert msgpack_numpy.unpackb(ws.recv()) == {"t": 1}
        for message, expected in bad:
            ws.send(message)
            reply = ws.recv(timeout=5)
            assert isinstance(reply, str) and expected in reply, reply
        ws.send(msgpack_numpy.packb(_frame()))
        assert msgpack_numpy.unpackb(ws.recv(timeout=5))["actions"].shape == (5, 7)
    _answers(th.url)


def test_wrong_keys_raise_in_the_openpi_client_and_it_can_go_on(gated) -> None:
    _, th = gated
    client = WebsocketClientPolicy(th.url)
    frame = _frame()
    frame["observation/images"] = frame.pop("observation/image")
    with pytest.raises(RuntimeError, match=r"'observation/image' \(got 'observation/images'\?\)"):
        client.infer(frame)
    assert client.infer(_frame())["actions"].shape == (5, 7)
    assert client.infer({"__ctrl__": "reset", "seed": np.int64(3)})["seed"] == 3  # numpy scalars are ints too
    _answers(th.url)


def test_a_missing_required_camera_is_an_error_frame_and_the_client_goes_on() -> None:
    policy = GatedPolicy()
    mapping = PRESETS["libero"].requiring(("agentview", "wrist"))  # as build_server does for the policy's cameras
    server = PolicyServer(lambda: TTSPolicy(policy, BaseConfig().build()), mapping, {"t": 1}, ServerOptions(port=0))
    with ServerThread(server) as th:
        client = WebsocketClientPolicy(th.url)
        with pytest.raises(RuntimeError, match="missing key\\(s\\) 'observation/wrist_image'"):
            client.infer(_frame())
        frame = {**_frame(), "observation/wrist_image": np.zeros((32, 32, 3), np.uint8)}
        assert client.infer(frame)["actions"].shape == (5, 7)


def test_oversized_message_closes_only_that_connection(gated) -> None:
    _, th = gated
    client = WebsocketClientPolicy(th.url)
    with pytest.raises(websockets.ConnectionClosed) as e:
        client.infer(_frame(size=256))  # 196 KiB > 64 KiB
    assert e.value.rcvd is not None and e.value.rcvd.code == 1009
    _answers(th.url)


def _wait_until(cond, timeout: float = 5.0) -> None:
    deadline = time.monotonic() + timeout
    while not cond():
        assert time.monotonic() < deadline, "condition not reached"
        time.sleep(0.01)


def test_client_disconnecting_mid_request_leaves_the_server_answering(gated) -> None:
    policy, th = gated
    with connect(th.url, max_size=None) as ws:
        ws.recv()
        ws.send(msgpack_numpy.packb(_frame("slow")))
        assert policy.started.wait(5)
    policy.release.set()  # the reply now goes to a closed connection
    _answers(th.url)
    _wait_until(lambda: th.server.active == 0)


def test_a_stuck_client_blocks_neither_handshakes_nor_other_replies(gated) -> None:
    policy, th = gated
    stalled = socket.create_connection(("127.0.0.1", th.port))
    stalled.sendall(b"GET / HTTP/1.1\r\nHost: x\r\n")  # a handshake that never completes
    with connect(th.url, max_size=None) as slow:
        slow.recv()
        slow.send(msgpack_numpy.packb(_frame("slow")))
        assert policy.started.wait(5)  # inference is now blocked
        t0 = time.monotonic()
        with connect(th.url, max_size=None, open_timeout=2) as other:
            assert msgpack_numpy.unpackb(other.recv(timeout=2)) == {"t": 1}
            other.send(b"\xc1")
            assert "malformed" in other.recv(timeout=2)
            with urllib.request.urlopen(f"http://127.0.0.1:{th.port}/healthz", timeout=2) as r:
                assert r.status == 200
            assert time.monotonic() - t0 < 2.0
            policy.release.set()
            assert msgpack_numpy.unpackb(slow.recv(timeout=5))["actions"].shape == (5, 7)
            other.send(msgpack_numpy.packb(_frame()))
            assert msgpack_numpy.unpackb(other.recv(timeout=5))["actions"].shape == (5, 7)
    stalled.close()


def test_policy_exception_sends_the_traceback_and_closes_that_connection_only(gated) -> None:
    _, th = gated
    client = WebsocketClientPolicy(th.url)
    with pytest.raises(RuntimeError, match="boom from the policy"):
        client.infer(_frame("boom"))
    with pytest.raises(websockets.ConnectionClosed) as e:
        client.infer(_frame())
    assert e.value.rcvd is not None and e.value.rcvd.code == 1011
    _answers(th.url)


def test_api_key_is_checked_and_required_off_loopback() -> None:
    policy = GatedPolicy()
    with _gated_server(policy, api_key="s3cret") as th:
        for key in (None, "wrong"):
            with pytest.raises(websockets.InvalidStatus) as e:
                WebsocketClientPolicy(th.url, api_key=key)
            assert e.value.response.status_code == 401
        assert WebsocketClientPolicy(th.url, api_key="s3cret").infer(_frame())["actions"].shape == (5, 7)
        with urllib.request.urlopen(f"http://127.0.0.1:{th.port}/healthz", timeout=5) as r:
            assert r.status == 200
    with pytest.raises(ValueError, match="API key"):
        ServerOptions(host="0.0.0.0").check()
    ServerOptions(host="0.0.0.0", api_key="k").check()
    ServerOptions(host="::1").check()


def test_client_limit_answers_503_until_a_slot_frees() -> None:
    policy = GatedPolicy()
    with _gated_server(policy, max_clients=1) as th:
        first = WebsocketClientPolicy(th.url)
        with pytest.raises(websockets.InvalidStatus) as e:
            WebsocketClientPolicy(th.url)
        assert e.value.response.status_code == 503
        first._ws.close()  # the openpi client has no close()
        _wait_until(lambda: th.server.active == 0)
        _answers(th.url)


# ------------------------------------------------------------------ the CLI process


def test_etts_serve_process_answers_and_stops_on_sigterm() -> None:
    port = free_port()
    proc = start_server(["tabletop", "--set", "strategy.epsilon=0.0"], port, timeout_s=30)
    try:
        client = WebsocketClientPolicy(f"ws://127.0.0.1:{port}")
        assert client.get_server_metadata()["strategy"]["epsilon"] == 0.0
        env = load_plan("tabletop").base.env.build()
        obs = env.reset(env.tasks()[0].name, 0, 0)
        assert client.infer(to_frame(obs, PRESETS["tabletop"]))["actions"].shape == (1, 3)
    finally:
        proc.send_signal(signal.SIGTERM)
        assert proc.wait(timeout=15) == 0


@pytest.mark.faults
def test_an_idle_client_is_closed_so_it_cannot_hold_the_last_slot() -> None:
    policy = GatedPolicy()
    with _gated_server(policy, max_clients=1, idle_timeout=0.3) as th:
        busy = WebsocketClientPolicy(th.url)
        for _ in range(4):  # requests closer together than the timeout keep a connection open
            assert busy.infer(_frame())["actions"].shape == (5, 7)
            time.sleep(0.15)
        with pytest.raises(websockets.InvalidStatus):
            WebsocketClientPolicy(th.url)  # the slot is held...
        _wait_until(lambda: th.server.active == 0)  # ...until the client has been idle for 0.3 s
        with pytest.raises(websockets.ConnectionClosed) as e:
            busy._ws.recv(timeout=1)
        assert e.value.rcvd is not None and "idle for 0.3 s" in e.value.rcvd.reason
        _answers(th.url)


@pytest.mark.faults
def test_a_client_sending_a_frame_slowly_is_closed_at_the_idle_timeout() -> None:
    policy = GatedPolicy()
    with _gated_server(policy, max_clients=1, idle_timeout=0.3, close_timeout=0.2) as th, connect(th.url) as ws:
        ws.recv(timeout=5)  # metadata
        ws.socket.sendall(bytes([0x82, 0xFE, 0x10, 0x00, 1, 2, 3, 4, 5]))  # 1 of 4096 masked bytes, then nothing
        _wait_until(lambda: th.server.active == 0)
        _answers(th.url)


@pytest.mark.faults
def test_serve_refuses_a_port_in_use_or_out_of_range_with_one_line(capsys) -> None:
    from etts.cli.serve import main as serve_main

    with socket.create_server(("127.0.0.1", 0)) as taken:
        port = taken.getsockname()[1]
        assert serve_main(["tabletop", "--port", str(port)]) == 2
    err = capsys.readouterr().err
    assert f"etts serve: error: 127.0.0.1:{port} is in use by another process; pick another --port" in err
    assert err.count("\n") == 1
    with pytest.raises(SystemExit) as e:
        serve_main(["tabletop", "--port", "99999"])
    assert e.value.code == 2 and "argument --port: must be in 0-65535, got 99999" in capsys.readouterr().err
    assert serve_main(["tabletop", "--idle-timeout", "nan"]) == 2
    assert "idle_timeout must be a finite number" in capsys.readouterr().err
    assert serve_main(["tabletop", "--max-message-mb", "nan"]) == 2
    assert "--max-message-mb must be a finite number > 0, got nan" in capsys.readouterr().err
