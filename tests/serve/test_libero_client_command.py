"""`python -m etts.serve.libero_client`'s settings (no server, no simulator): openpi's defaults,
the old flags, `--set` and `--config`, a bad key or value one line and exit 2."""

from __future__ import annotations

import pytest

from etts.serve.libero_client import ClientConfig, LoopArgs, client_args, main


def test_the_defaults_are_openpis():
    assert client_args([]).loop_args() == LoopArgs()
    assert (LoopArgs().resize_size, LoopArgs().replan_steps, LoopArgs().num_steps_wait, LoopArgs().seed,
            LoopArgs().resolution, LoopArgs().num_trials_per_task) == (224, 5, 10, 7, 256, 50)


def test_the_loop_renders_as_liberos_own_env_unless_told_otherwise():
    from etts.envs.libero import LIBERO_RENDER, LiberoConfig
    from etts.serve.libero_client import render_settings

    assert client_args([]).loop_args().render == "libero"
    assert client_args(["--render", "simplified"]).loop_args().render == "simplified"
    libero = LiberoConfig(**render_settings("libero"))
    assert (libero.msaa, libero.shadow_size, libero.shadows, libero.mesh_detail) == (4, 4096, True, 1.0)
    assert render_settings("libero") == LIBERO_RENDER and render_settings("simplified") == {}
    simplified = LiberoConfig(**render_settings("simplified"))
    assert (simplified.msaa, simplified.shadow_size, simplified.mesh_detail) == (0, 0, 0.2)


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
    (["--render", "mujoco"], "render must be one of 'libero', 'simplified', got 'mujoco'"),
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


# ------------------------------------------------------------------ LIBERO-Plus tasks


def test_plus_tasks_are_a_comma_list_or_a_list_and_the_rest_keeps_openpis_defaults():
    args = client_args(["--plus-tasks", "libero_goal/1109, libero_goal/1111"]).loop_args()
    assert args.plus_tasks == ["libero_goal/1109", "libero_goal/1111"] and args.tasks == []
    assert args.task_suite_name == "libero_goal"  # theirs, not the --suite default
    assert (args.num_trials_per_task, args.first_trial, args.max_steps) == (50, 0, 0)  # 0: the suite's
    assert (args.resize_size, args.replan_steps, args.num_steps_wait, args.seed, args.resolution) == (224, 5, 10, 7, 256)
    args = client_args(["--set", "plus_tasks=[libero_goal/1109]", "--trials", "1", "--first-trial", "3",
                        "--max-steps", "20"]).loop_args()
    assert (args.plus_tasks, args.num_trials_per_task, args.first_trial, args.max_steps) == (
        ["libero_goal/1109"], 1, 3, 20)


def test_from_config_takes_the_defaults_rewrites_and_init_states():
    from etts.spec.plan import load_plan

    base = load_plan("default").base
    args = client_args(["--from-config", "default"]).loop_args()
    assert args.plus_tasks == base.tasks and args.plus_tasks[0] == "libero_goal/1109" and len(args.plus_tasks) == 39
    assert (args.first_trial, args.num_trials_per_task, args.max_steps) == (base.first_episode, base.episodes, 0) == (0, 1, 0)
    assert (args.replan_steps, args.num_steps_wait, args.resize_size) == (5, 10, 224)  # openpi's, not the config's
    args = client_args(["--from-config", "default", "--trials", "2", "--first-trial", "1"]).loop_args()
    assert (args.num_trials_per_task, args.first_trial) == (2, 1)  # the flags win
    lib = client_args(["--from-config", "libero_object_default"]).loop_args()  # a LIBERO config: its suite, all tasks
    assert (lib.task_suite_name, lib.tasks, lib.plus_tasks) == ("libero_object", [], [])


@pytest.mark.parametrize(("argv", "message"), [
    (["--plus-tasks", "libero_goal/x"], "plus_tasks: 'libero_goal/x' is not a LIBERO-Plus task <suite>/<index>"),
    (["--plus-tasks", "goal/1109"], "plus_tasks: 'goal/1109' is not a LIBERO-Plus task"),
    (["--tasks", "1", "--plus-tasks", "libero_goal/1109"], "tasks (LIBERO task indices) and plus_tasks"),
    (["--from-config", "default", "--plus-tasks", "libero_goal/1109"], "from_config takes the config's tasks"),
    (["--from-config", "tabletop"], "from_config: tabletop runs env 'tabletop'"),
    (["--max-steps", "0"], "max_steps must be in [1, inf), got 0"),
])
def test_a_bad_plus_task_or_config_is_one_line_and_exit_2(argv, message, capsys):
    try:
        code = main(argv)
    except SystemExit as e:
        code = e.code
    err = capsys.readouterr().err
    assert code == 2 and message in err and err.count("\n") == 1, err


def test_a_task_past_the_suites_is_one_line_and_exit_2(capsys):
    pytest.importorskip("liberoplus")  # the task index is the package's
    assert main(["--plus-tasks", "libero_goal/99999"]) == 2
    err = capsys.readouterr().err
    assert "unknown task 'libero_goal/99999'; valid tasks: libero_goal/0 ..." in err and err.count("\n") == 1, err


def test_compare_pairs_full_task_names_and_old_index_lines(tmp_path, capsys):
    import json

    from etts.eval.store.results import EpisodeKey, EpisodeResult, ResultsStore

    with ResultsStore(tmp_path / "results.sqlite") as store:
        store.save_arm("base", {})
        for task, ep, ok in (("libero_goal/1109", 0, True), ("libero_goal/1111", 0, False), ("libero_object/3", 1, True)):
            store.write(EpisodeResult(EpisodeKey("base", task, ep, 42), success=ok, steps=9, status="ok", wall_s=1.0,
                                      calls={}))
    loop = tmp_path / "loop.jsonl"
    lines = [{"success": True, "task": "libero_goal/1109", "episode": 0},  # LIBERO-Plus: the full name
             {"success": True, "task": "libero_goal/1111", "episode": 0},
             {"success": False, "task": 3, "episode": 1},  # an old line: an index of the default suite
             {"success": True, "task": 4, "episode": 0, "suite": "libero_object"}]  # not in the store
    loop.write_text("".join(json.dumps(r) + "\n" for r in lines))
    assert main(["--compare", str(tmp_path), f"base={loop}"]) == 0
    row = capsys.readouterr().out.splitlines()[-1]
    assert row == "| base | 3 | 2/3 (67 %) | 2/3 (67 %) | +0 | 1 / 1 / 1 |", row


def test_compare_counts_every_seed_of_the_store_and_every_loop_file(tmp_path, capsys):
    import json

    from etts.eval.store.results import EpisodeKey, EpisodeResult, ResultsStore

    with ResultsStore(tmp_path / "results.sqlite") as store:
        store.save_arm("etts", {})
        for seed, wins in ((42, (True, False)), (7, (True, True))):  # a run with repeats: two seeds
            for task, ok in zip(("libero_goal/1109", "libero_goal/1111"), wins, strict=True):
                store.write(EpisodeResult(EpisodeKey("etts", task, 0, seed), success=ok, steps=9, status="ok",
                                          wall_s=1.0, calls={}))
    first, second = tmp_path / "a.jsonl", tmp_path / "b.jsonl"
    first.write_text("".join(json.dumps({"success": ok, "task": t, "episode": 0}) + "\n"
                             for t, ok in (("libero_goal/1109", False), ("libero_goal/1111", False))))
    second.write_text(json.dumps({"success": True, "task": "libero_goal/1109", "episode": 0}) + "\n")
    assert main(["--compare", str(tmp_path), f"etts={first},{second}"]) == 0
    row = capsys.readouterr().out.splitlines()[-1]
    assert row == "| etts | 2 | 3/4 (75 %) | 1/3 (33 %) | -42 | – (several samples per episode) |", row
