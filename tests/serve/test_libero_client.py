"""openpi's LIBERO loop (unmodified `WebsocketClientPolicy`, its defaults) against a real
`etts serve libero_object_default` process: chunks, image convention, episodes without resets, required cameras."""

from __future__ import annotations

import signal
import subprocess
from collections.abc import Iterator

import numpy as np
import pytest
from openpi_client.websocket_client_policy import WebsocketClientPolicy

from etts.eval.runner import run_episode
from etts.eval.store.results import EpisodeKey
from etts.serve.libero_client import LoopArgs, run_loop, summary
from etts.spec.build import build_policy
from etts.spec.plan import load_plan, select_arm
from tests.serve.util import free_port, start_server

pytestmark = [
    pytest.mark.sim,
    pytest.mark.filterwarnings("ignore:connect\\(\\) must be used as a context manager:DeprecationWarning"),
]
TASK, STATES = 0, 2  # libero_object/0 (alphabet soup), init states 0 and 1: short episodes


@pytest.fixture(scope="module")
def served() -> Iterator[int]:
    """`etts serve libero_object_default --arm base` (the embedded policy, libero preset) on loopback."""
    pytest.importorskip("libero")
    port = free_port()
    proc = start_server(["libero_object_default", "--arm", "base"], port, timeout_s=180, poll_s=0.5, stdout=subprocess.DEVNULL)
    try:
        yield port
    finally:
        proc.send_signal(signal.SIGTERM)
        proc.wait(timeout=30)


def test_metadata_and_a_missing_required_camera_keep_the_connection(served: int) -> None:
    client = WebsocketClientPolicy("127.0.0.1", served)
    meta = client.get_server_metadata()
    chunk = meta["action_space"]["chunk"]
    # the libero preset's `auto` fill: the embedded policy's shipped chunk head
    assert (chunk["length"], chunk["policy_horizon"], chunk["fill"]) == (5, 1, "head")
    obs = meta["observation"]
    assert obs["image_transform"]["name"] == "hflip"
    assert obs["required_images"] == ["observation/image", "observation/wrist_image"]  # the policy needs both
    frame = {"observation/image": np.zeros((224, 224, 3), np.uint8), "observation/state": np.zeros(8), "prompt": "p"}
    with pytest.raises(RuntimeError, match="missing key\\(s\\) 'observation/wrist_image'"):
        client.infer(frame)
    frame["observation/wrist_image"] = frame["observation/image"]
    assert client.infer(frame)["actions"].shape == (5, 7)  # the same connection answers


def test_openpi_libero_loop_gets_the_success_of_etts_run(served: int) -> None:
    args = LoopArgs(port=served, task_suite_name="libero_object", num_trials_per_task=STATES, tasks=[TASK])
    results = run_loop(args)  # one connection, no reset: two episodes, split by the state jump
    assert [r["error"] for r in results] == [None] * STATES
    assert all(n == 5 for r in results for n in r["chunks"])
    served_wins = summary(results)["successes"]

    arm, cfg = select_arm(load_plan("libero_object_default"), "base")
    env, tts = cfg.env.build(), build_policy(cfg)
    spec = env.tasks()[TASK]
    run_wins = sum(
        run_episode(env, tts, EpisodeKey(arm, spec.name, ep, cfg.seed), spec, TASK, None).success
        for ep in range(STATES)
    )
    env.close()
    assert run_wins == STATES  # the states were picked as ones `etts run` solves
    assert abs(served_wins - run_wins) <= 1  # within the noise of two stochastic episodes
