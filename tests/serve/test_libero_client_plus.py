"""openpi's LIBERO loop on a LIBERO-Plus rewrite (the default's first task) through the client's
command line, against an in-process server: the rewrite is the prompt, the lines name the task in full."""

from __future__ import annotations

import json

import numpy as np
import pytest

from etts.engine.strategies import BaseConfig
from etts.engine.tts_policy import TTSPolicy
from etts.serve.libero_client import main
from etts.serve.mapping import PRESETS
from etts.serve.server import PolicyServer, ServerOptions, ServerThread
from tests.conftest import RecordingPolicy

pytestmark = [
    pytest.mark.sim,
    pytest.mark.filterwarnings("ignore:connect\\(\\) must be used as a context manager:DeprecationWarning"),
]
TASK = "libero_goal/1109"  # the default's first rewrite


def test_the_loop_runs_a_rewrite_with_its_instruction_and_writes_its_full_name(tmp_path):
    pytest.importorskip("liberoplus")
    from etts.envs.libero import plus_tasks as pt

    policy = RecordingPolicy(action_dim=7)
    server = PolicyServer(lambda: TTSPolicy(policy, BaseConfig().build()), PRESETS["libero"], {}, ServerOptions(port=0))
    out = tmp_path / "loop.jsonl"
    with ServerThread(server) as th:
        code = main(["--port", str(th.port), "--plus-tasks", TASK, "--trials", "1", "--max-steps", "10",
                     "--out", str(out)])
    assert code == 0
    (line,) = [json.loads(s) for s in out.read_text().splitlines()]
    assert (line["task"], line["episode"], line["error"], line["success"]) == (TASK, 0, None, False)
    assert (line["steps"], line["chunks"]) == (20, [5, 5])  # 10 wait steps, then two chunks of openpi's 5
    rewrite = pt.clean_instruction(pt.lookup(TASK))
    assert rewrite != pt.base_instruction(pt.lookup(TASK).base)
    assert policy.prompts and {p.instruction for p in policy.prompts} == {rewrite}
    assert np.isfinite(line["seconds"])
