"""A store bound to its config: resume refuses another config, names the keys, and writes nothing."""

from __future__ import annotations

import json
import sqlite3
from pathlib import Path

import pytest

from etts.cli import main
from etts.eval.store.binding import StoreMismatch, check_resume, differences
from etts.eval.store.episode_config import config_hash

ARGS = ["run", "tabletop", "--episodes", "1", "--set", "tasks=[tabletop/0]", "--no-progress", "--no-report"]


def snapshot(folder: Path) -> dict[str, bytes]:
    """Every file under `folder` with its bytes."""
    return {str(p.relative_to(folder)): p.read_bytes() for p in sorted(folder.rglob("*")) if p.is_file()}


@pytest.fixture
def run_dir(tmp_path):
    out = tmp_path / "run"
    assert main([*ARGS, "--out", str(out)]) == 0
    return out


def test_resume_with_a_changed_knob_is_refused_naming_the_arm_and_the_knob(run_dir, capsys):
    capsys.readouterr()
    assert main([*ARGS, "--out", str(run_dir), "--resume", "--set", "strategy.threshold=0.6"]) == 2
    err = capsys.readouterr().err
    assert "arm 'etts'" in err and "strategy.threshold: 0.4 -> 0.6" in err
    assert "--resume --reset-arm etts" in err and "another --out" in err


@pytest.mark.parametrize("extra", [
    [],  # episodes there, no --resume
    ["--resume", "--set", "strategy.threshold=0.6"],  # another config
    ["--resume", "--set", "tasks=[tabletop/9]"],  # a task the env lacks
    ["--resume", "--reset-arm", "nope"],  # an arm the run lacks
])
def test_a_refused_run_leaves_the_directory_byte_for_byte_unchanged(run_dir, extra, capsys):
    before = snapshot(run_dir)
    assert main([*ARGS, "--out", str(run_dir), *extra]) == 2
    assert snapshot(run_dir) == before
    assert "etts: error:" in capsys.readouterr().err


def test_a_refused_run_into_a_new_directory_leaves_nothing(tmp_path):
    out = tmp_path / "new"
    assert main([*ARGS, "--out", str(out), "--set", "tasks=[tabletop/9]"]) == 2
    assert not out.exists()


def test_more_episodes_tasks_and_arms_resume_into_the_same_store(tmp_path, capsys):
    out = tmp_path / "run"
    base = ["run", "tabletop_table", "--out", str(out), "--no-progress", "--no-report", "--set", "tasks=[tabletop/0]"]
    assert main([*base, "--episodes", "1", "--arms", "base,etts"]) == 0
    con = sqlite3.connect(out / "results.sqlite")
    first = con.execute("SELECT arm, episode, finished_at FROM episodes ORDER BY arm, episode").fetchall()
    assert main([*base, "--episodes", "2", "--arms", "base,etts,robomonkey", "--resume"]) == 0
    rows = con.execute("SELECT arm, episode, finished_at FROM episodes ORDER BY arm, episode").fetchall()
    assert len(rows) == 6 and set(first) <= set(rows)
    hashes = dict(con.execute("SELECT name, config_hash FROM arms"))
    assert set(hashes) == {"base", "etts", "robomonkey"} and all(len(h) == 16 for h in hashes.values())
    assert "2 already in the store, 4 to run" in capsys.readouterr().err


def _two_arms(path: Path, b_epsilon: float) -> Path:
    path.write_text("include: tabletop.yaml\ntasks: [tabletop/0]\nepisodes: 1\narms:\n"
                    "  - {name: a, set: {strategy.epsilon: 0.0}}\n"
                    f"  - {{name: b, set: {{strategy.epsilon: {b_epsilon}}}}}\n")
    return path


def test_reset_arm_reruns_that_arm_alone_under_the_new_config(tmp_path, capsys):
    out, cfg = tmp_path / "run", tmp_path / "two.yaml"
    args = ["run", str(cfg), "--out", str(out), "--no-progress", "--no-report"]
    _two_arms(cfg, 0.2)
    assert main([*args, "--videos", "1"]) == 0
    con = sqlite3.connect(out / "results.sqlite")
    a_before = con.execute("SELECT finished_at, steps FROM episodes WHERE arm='a'").fetchall()
    old_video = out / con.execute("SELECT video FROM episodes WHERE arm='b'").fetchone()[0]
    _two_arms(cfg, 0.3)
    capsys.readouterr()
    assert main([*args, "--resume"]) == 2
    assert "arm 'b'" in (err := capsys.readouterr().err) and "strategy.epsilon: 0.2 -> 0.3" in err
    assert main([*args, "--resume", "--reset-arm", "b"]) == 0
    assert con.execute("SELECT finished_at, steps FROM episodes WHERE arm='a'").fetchall() == a_before
    assert json.loads(con.execute("SELECT config FROM arms WHERE name='b'").fetchone()[0])["strategy"]["epsilon"] == 0.3
    assert con.execute("SELECT COUNT(*) FROM episodes WHERE arm='b'").fetchone()[0] == 1
    assert not old_video.exists()  # the reset arm's old rollout went with its episodes
    assert main([*args, "--resume"]) == 0  # now bound to the new config


def test_reset_arm_and_retry_errors_need_resume(capsys):
    assert main([*ARGS, "--reset-arm", "etts"]) == 2
    assert "--reset-arm works on an existing store: add --resume" in capsys.readouterr().err
    assert main([*ARGS, "--retry-errors"]) == 2
    assert "--retry-errors works on an existing store: add --resume" in capsys.readouterr().err


def test_workers_must_be_positive(capsys):
    with pytest.raises(SystemExit) as e:
        main([*ARGS, "--runner", "ray", "--workers", "0"])
    assert e.value.code == 2 and "--workers: must be at least 1, got 0" in capsys.readouterr().err


def test_the_hash_covers_what_changes_an_episode_and_not_where_or_how_it_is_run():
    cfg = {"env": {"type": "tabletop"}, "policy": {"type": "p"}, "strategy": {"type": "etts", "threshold": 0.4},
           "verifier": {"type": "vlm", "backend": {"type": "openai", "timeout_s": 60, "retries": 3}},
           "seed": 42, "max_steps": None, "episodes": 5, "out": "runs/a", "tasks": [], "videos": 0}
    same = {**cfg, "episodes": 50, "out": "elsewhere", "tasks": ["t"], "videos": 2,
            "verifier": {"type": "vlm", "backend": {"type": "openai", "timeout_s": 5, "retries": 0}}}
    assert config_hash(cfg) == config_hash(same) and differences(cfg, same) == []
    for key, value in (("seed", 1), ("strategy", {"type": "etts", "threshold": 0.5}), ("max_steps", 10)):
        assert config_hash(cfg) != config_hash({**cfg, key: value})
    assert differences(cfg, {**cfg, "strategy": {"type": "etts", "threshold": 0.5}}) == ["strategy.threshold: 0.4 -> 0.5"]


def test_the_chunked_protocol_binds_only_away_from_one_action_per_query():
    """`replan: 1` (the default) hashes as a config without the key, so stores recorded before it
    existed stay resumable; `replan: 5` or another `chunk_fill` under it is another protocol."""
    cfg = {"env": {"type": "tabletop"}, "policy": {"type": "p"}, "strategy": {"type": "base"}, "seed": 42}
    assert config_hash(cfg) == config_hash({**cfg, "replan": 1, "chunk_fill": "auto"})
    assert config_hash(cfg) == config_hash({**cfg, "replan": 1, "chunk_fill": "hold"})
    five = {**cfg, "replan": 5, "chunk_fill": "auto"}
    assert config_hash(five) != config_hash(cfg)
    assert config_hash(five) != config_hash({**five, "chunk_fill": "hold"})


def test_modules_a_strategy_never_calls_do_not_bind_its_episodes():
    cfg = {"env": {"type": "tabletop"}, "policy": {"type": "p"}, "seed": 42, "max_steps": None,
           "verifier": {"type": "plan_grounded", "base": {"type": "none"}}, "action_verifier": {"type": "reward_model", "path": "a"},
           "advisor": {"type": "plan_grounded"}}
    verifier = {"verifier": {"type": "plan_grounded", "base": {"type": "scene_consistency", "model": "m"}}}
    av, advisor = {"action_verifier": {"type": "reward_model", "path": "b"}}, {"advisor": {"type": "none"}}
    for strategy, unbound, bound in (
        ({"type": "base"}, [verifier, av, advisor], []),
        ({"type": "best_of_n", "samples": 4}, [advisor], [verifier, av]),
        ({"type": "robomonkey"}, [verifier, advisor], [av]),
        ({"type": "etts"}, [], [verifier, av, advisor]),
    ):
        arm = {**cfg, "strategy": strategy}
        for change in unbound:
            assert differences(arm, {**arm, **change}) == [] and config_hash(arm) == config_hash({**arm, **change}), strategy
        for change in bound:
            assert differences(arm, {**arm, **change}), (strategy, change)
    # a base arm stays resumable in a store whose verifier changed; the etts arm is refused
    check_resume({"base": {**cfg, "strategy": {"type": "base"}}}, {"base": 3}, {"base": {**cfg, **verifier, "strategy": {"type": "base"}}},
                 resume=True)
    with pytest.raises(StoreMismatch, match="verifier.base.type"):
        check_resume({"etts": {**cfg, "strategy": {"type": "etts"}}}, {"etts": 3}, {"etts": {**cfg, **verifier, "strategy": {"type": "etts"}}},
                     resume=True)


def test_arms_whose_episodes_have_no_recorded_config_are_adopted_with_a_warning():
    check = check_resume({}, {"etts": 3}, {"etts": {"seed": 1}}, resume=True, where="S")
    assert check.adopted == ["etts"] and "--reset-arm etts" in check.warnings[0]
    with pytest.raises(StoreMismatch, match="S already holds 3 episodes; pass --resume"):
        check_resume({}, {"etts": 3}, {"etts": {"seed": 1}}, resume=False, where="S")
    # an arm recorded without episodes is just replaced
    assert check_resume({"etts": {"seed": 0}}, {}, {"etts": {"seed": 1}}, resume=True).warnings == []


def test_a_store_written_before_config_hashes_is_checked_against_its_recorded_config(run_dir, capsys):
    con = sqlite3.connect(run_dir / "results.sqlite")
    with con:  # as a store of the previous schema holds it: the config, no hash column
        con.execute("ALTER TABLE arms DROP COLUMN config_hash")
    con.close()
    assert main([*ARGS, "--out", str(run_dir), "--resume", "--set", "seed=7"]) == 2
    assert "seed: 42 -> 7" in capsys.readouterr().err
    assert main([*ARGS, "--out", str(run_dir), "--resume", "--episodes", "2"]) == 0
    con = sqlite3.connect(run_dir / "results.sqlite")
    assert con.execute("SELECT config_hash FROM arms").fetchone()[0] is not None
    assert con.execute("SELECT COUNT(*) FROM episodes").fetchone()[0] == 2
