"""`etts expert`, `etts data demos` and `etts eval oracle`: settings parsed and refused before anything starts."""

import pytest


def test_record_steps_without_a_takeover_is_refused_with_the_reason(tmp_path, capsys):
    from etts.cli.libero import demos_main

    with pytest.raises(SystemExit) as e:
        demos_main(["--out", str(tmp_path / "d"), "--record-steps", "5"])
    assert e.value.code == 2
    err = capsys.readouterr().err
    assert "--record-steps" in err and "needs --takeover CKPT" in err
    assert not (tmp_path / "d").exists()  # nothing was started


def test_expert_demos_and_oracle_take_set_and_a_config_file(tmp_path):
    from etts.cli.libero import demos_args, expert_args, oracle_args

    cfg = expert_args(["--task", "all", "--render", "--set", "episodes=3", "--set", "order=episode"])
    assert (cfg.task, cfg.render, cfg.episodes, cfg.order, cfg.workers) == ("all", True, 3, "episode", 1)
    assert expert_args(["--set", "task=[1, 2]"]).task == [1, 2]
    f = tmp_path / "demos.yaml"
    f.write_text("suite: libero_goal\ntasks: [0, 1]\nout: d\nnoise: 0.2\n")
    cfg = demos_args(["--config", str(f), "--size", "64", "--set", "seed=4"])
    assert (cfg.suite, cfg.tasks, cfg.out, cfg.noise, cfg.size, cfg.seed, cfg.workers) == (
        "libero_goal", [0, 1], "d", 0.2, 64, 4, 0)  # workers 0: one per core, as before
    cfg = oracle_args(["--suite", "libero_goal", "--tasks", "1,2,4,6,8,9", "--set", "states=[40, 41, 42]"])
    assert (cfg.tasks, cfg.states) == ("1,2,4,6,8,9", [40, 41, 42])
    assert oracle_args([]).states == "40,41"


@pytest.mark.parametrize(("main", "argv", "message"), [
    ("expert_main", ["--set", "tsk=1"], "unknown key 'tsk'; did you mean 'task'?"),
    ("expert_main", ["--task", "0,x"], "task must be a whole number >= 0, a comma list (0,1,2), a list or all, got '0,x'"),
    ("expert_main", ["--order", "tasks"], "order must be one of 'task', 'episode', got 'tasks'"),
    ("demos_main", ["--out", "d", "--set", "episodes=0"], "episodes must be in [1, inf), got 0"),
    ("demos_main", ["--out", "d", "--noise", "-1"], "noise must be in [0, inf), got -1"),
    ("oracle_main", ["--states", "-1"], "states must be a whole number >= 0"),
    ("oracle_main", ["--set", "state=40"], "unknown key 'state'; did you mean 'states'?"),
])
def test_a_bad_key_or_value_is_one_line_naming_it_and_exit_2(main, argv, message, capsys):
    import etts.cli.libero

    with pytest.raises(SystemExit) as e:
        getattr(etts.cli.libero, main)(argv)
    err = capsys.readouterr().err
    assert e.value.code == 2 and message in err and err.count("\n") == 1, err


def test_every_old_flag_is_in_the_help(capsys):
    from etts.cli import main

    for name, flags in [
        ("expert", "--suite --task --episodes --start --workers --seed --render --order"),
        ("data demos", "--suite --tasks --episodes --out --workers --size --seed --max-attempts --noise --takeover "
                       "--takeover-steps --takeover-min --record-steps"),
        ("eval oracle", "--suite --tasks --states"),
    ]:
        with pytest.raises(SystemExit) as e:
            main([*name.split(), "--help"])
        out = capsys.readouterr().out
        assert e.value.code == 0 and all(f in out for f in [*flags.split(), "--set", "--config"]), name
