"""`openpi`: openpi-client against a real websocket server on loopback speaking openpi's protocol."""

from __future__ import annotations

import socket

import numpy as np
import pytest

from etts.policies.openpi import OpenPIConfig
from etts.types import Prompt
from tests.policies.common import INSTRUCTION, observation
from tests.policies.openpi_server import LoopbackServer, NoisyChunkPolicy

# openpi-client 0.1.2 opens its connection without a context manager; websockets 17 warns about it.
pytestmark = pytest.mark.filterwarnings("ignore:connect\\(\\) must be used:DeprecationWarning")


@pytest.fixture
def server():
    with LoopbackServer(NoisyChunkPolicy(), metadata={"action_dim": 7, "robot": "panda"}) as s:
        yield s


def images():
    rng = np.random.default_rng(0)
    return {"agentview": rng.integers(0, 256, (128, 160, 3), dtype=np.uint8),
            "wrist": rng.integers(0, 256, (64, 64, 3), dtype=np.uint8)}


def obs_with_two_cameras():
    base = observation(images()["agentview"], state=np.arange(8, dtype=np.float64))
    return type(base)(images=images(), state=base.state, instruction=INSTRUCTION)


def test_metadata_requests_and_repeated_sampling(server):
    pol = OpenPIConfig(port=server.port).build()
    assert pol.actor.metadata == {"action_dim": 7, "robot": "panda"} and pol.action_dim == 7
    obs = obs_with_two_cameras()
    [trace] = pol.sample_reasoning(obs, Prompt(INSTRUCTION), 1, np.random.default_rng(0))
    assert trace.fields == {"subtask": INSTRUCTION} and trace.format == "text"
    acts = pol.sample_actions(obs, Prompt(INSTRUCTION), trace, 3, np.random.default_rng(0))
    assert acts.shape == (3, 4, 7)
    assert not np.allclose(acts[0], acts[1])  # N samples are N server calls with fresh noise
    req = server.policy.received[0]
    assert set(req) == {"observation/image", "observation/wrist_image", "observation/state", "prompt"}
    assert req["observation/image"].shape == (224, 224, 3) and req["observation/image"].dtype == np.uint8
    assert req["observation/state"].dtype == np.float32 and req["observation/state"][3] == 3.0
    assert req["prompt"] == INSTRUCTION and np.all(acts[:, :, 0] == len(INSTRUCTION))


def test_keys_horizon_and_missing_cameras_are_configurable(server):
    cfg = OpenPIConfig(port=server.port, images={"observation/exterior_image_1_left": "agentview",
                       "observation/wrist_image_left": "no_such_camera"}, state_key=None, image_size=0,
                       action_horizon=1, extra={"observation/joint_position": np.zeros(7)})
    pol = cfg.build()
    acts = pol.sample_actions(obs_with_two_cameras(), Prompt("pick"), pol.sample_reasoning(
        obs_with_two_cameras(), Prompt("pick"), 1, np.random.default_rng(0))[0], 2, np.random.default_rng(0))
    assert acts.shape == (2, 7)  # a horizon of one returns single actions
    req = server.policy.received[-1]
    assert set(req) == {"observation/exterior_image_1_left", "observation/joint_position", "prompt"}
    assert req["observation/exterior_image_1_left"].shape == (128, 160, 3)


@pytest.mark.parametrize(("transform", "expected"), [("hflip", lambda im: im[:, ::-1]), ("none", lambda im: im)])
def test_images_are_sent_as_openpi_libero_checkpoints_were_trained(server, transform, expected):
    # openpi's LIBERO training images are LIBERO's bottom-up renders rotated by 180 degrees,
    # i.e. our upright images mirrored left-right (the adapter's default).
    pol = OpenPIConfig(port=server.port, image_size=0, image_transform=transform).build()
    obs = obs_with_two_cameras()
    pol.sample_actions(obs, Prompt("pick"), pol.sample_reasoning(obs, Prompt("pick"), 1, np.random.default_rng(0))[0],
                       1, np.random.default_rng(0))
    req = server.policy.received[-1]
    raw = images()["agentview"][::-1]  # what LIBERO itself renders
    if transform == "hflip":
        np.testing.assert_array_equal(req["observation/image"], raw[::-1, ::-1])  # openpi's img[::-1, ::-1]
    np.testing.assert_array_equal(req["observation/image"], expected(images()["agentview"]))
    np.testing.assert_array_equal(req["observation/wrist_image"], expected(images()["wrist"]))


def test_server_error_is_raised_with_its_traceback(server):
    pol = OpenPIConfig(port=server.port, prompt_key="instruction").build()  # the server needs "prompt"
    with pytest.raises(RuntimeError, match="KeyError: 'prompt'"):
        pol.actor.infer(obs_with_two_cameras(), "pick")


def test_no_server_is_a_clear_error():
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]  # nothing listens here once closed
    with pytest.raises(ConnectionError, match=f"no policy server at 127.0.0.1:{port}"):
        OpenPIConfig(host="127.0.0.1", port=port).build()
