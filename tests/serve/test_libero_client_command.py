"""`python -m etts.serve.libero_client`'s settings (no server, no simulator): openpi's defaults,
the old flags, `--set` and `--config`, a bad key or value one line and exit 2."""

from __future__ import annotations

import pytest

from etts.serve.libero_client import ClientConfig, LoopArgs, client_args, main


def test_the_defaults_are_openpis():
    assert client_args([]).loop_args() == LoopArgs()
    assert (LoopArgs().resize_size, LoopArgs().replan_steps, LoopArgs().num_steps_wait, LoopArgs().seed,
            LoopArgs().resolution, LoopArgs().num_trials_per_task) == (224, 5, 10, 7, 256, 50)


def test_the_old_flags_set_and_a_config_file(tmp_path):
    args = client_args(["--port", "8011", "--suite", "libero_goal", "--trials", "2", "--tasks", "0, 3",
                        "--replan-steps", "4", "--out", "e.jsonl"]).loop_args()
    assert (args.port, args.task_suite_name, args.num_trials_per_task, args.tasks, args.replan_steps) == (
        8011, "libero_goal", 2, [0, 3], 4)
    f = tmp_path / "client.yaml"
    f.write_text("tasks: [1]\ntrials: 3\n")
    cfg = client_args(["--config", str(f), "--set", "trials=5", "--set", "num_steps_wait=0"])
    assert isinstance(cfg, ClientConfig) and (cfg.loop_args().tasks, cfg.trials, cfg.num_steps_wait) == ([1], 5, 0)


@pytest.mark.parametrize(("argv", "message"), [
    (["--port", "0"], "port must be in [1, 65535], got 0"),
    (["--set", "port=70000"], "port must be in [1, 65535], got 70000"),
    (["--tasks", "a"], "tasks must be a whole number >= 0, a comma list (0,1,2), a list, got 'a'"),
    (["--set", "trails=2"], "unknown key 'trails'; did you mean 'trials'?"),
])
def test_a_bad_key_or_value_is_one_line_naming_it_and_exit_2(argv, message, capsys):
    with pytest.raises(SystemExit) as e:
        main(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and message in err and err.count("\n") == 1, err


def test_the_help_lists_the_old_flags_and_compare(capsys):
    with pytest.raises(SystemExit):
        main(["--help"])
    out = capsys.readouterr().out
    assert all(f in out for f in ("--host", "--port", "--suite", "--trials", "--tasks", "--replan-steps", "--out",
                                  "--set", "--config", "--compare"))
