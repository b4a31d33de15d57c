"""`etts bench env`: LIBERO and LIBERO-Plus env steps/s."""

import json

import pytest


@pytest.mark.sim
@pytest.mark.slow
def test_bench_env_prints_json_last(capsys):
    import json

    from etts.bench.env import main

    assert main(["--steps", "3", "--workers", "1", "--size", "32"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["steps_per_s"] > 0 and len(result["per_worker_steps_per_s"]) == 1 and result["size"] == 32


@pytest.mark.sim
@pytest.mark.slow
def test_bench_env_times_liberoplus(capsys):
    from etts.bench.env import main

    assert main(["--env", "libero_plus", "--category", "noise", "--steps", "3", "--workers", "1", "--size", "32"]) == 0
    result = json.loads(capsys.readouterr().out.strip().splitlines()[-1])
    assert result["env"] == "libero_plus" and result["tasks"] == ["libero_object/1396"] and result["steps_per_s"] > 0
