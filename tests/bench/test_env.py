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


def test_settings_take_set_and_a_repeated_task():
    from etts.bench.env import bench_args

    cfg = bench_args(["--env", "simpler", "--task", "a", "--task", "b", "--shadows", "--set", "msaa=4",
                      "--set", "mesh_detail=0.5"])
    assert (cfg.env, cfg.task, cfg.shadows, cfg.msaa, cfg.mesh_detail) == ("simpler", ["a", "b"], True, 4, 0.5)
    cfg = bench_args([])
    assert (cfg.task, cfg.workers, cfg.mesh_detail, cfg.size, cfg.steps, cfg.cameras) == ([], 0, None, 128, 200,
                                                                                          "agentview,wrist")


@pytest.mark.parametrize(("argv", "message"), [
    (["--env", "simplr"], "env must be one of 'libero', 'libero_plus', 'simpler', got 'simplr'; did you mean 'simpler'?"),
    (["--set", "mesh_detail=2"], "mesh_detail must be in (0, 1], got 2"),
    (["--set", "step=3"], "unknown key 'step'; did you mean 'steps'?"),
])
def test_a_bad_key_or_value_is_one_line_naming_it_and_exit_2(argv, message, capsys):
    from etts.bench.env import main

    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and message in err and err.count("\n") == 1, err
