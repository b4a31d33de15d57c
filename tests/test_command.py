"""`etts.command`: every command's settings as one config dataclass (the trainers' cases are in
tests/train/test_command.py): list flags that repeat, index settings, the trainers' re-export."""

from __future__ import annotations

from dataclasses import dataclass, field

import pytest

from etts.command import Indices, build_parser, index_list, parse_command, resolve_command
from etts.config import ConfigError, knob


@dataclass
class _Cmd:
    task: list[str] = field(default_factory=list, metadata={"doc": "repeatable"})
    tasks: Indices = field(default="", metadata={"doc": "indices"})
    steps: int = knob(1, ge=1, doc="steps")


def _parse(*argv: str) -> _Cmd:
    return parse_command("etts x", "", _Cmd, list(argv))


def test_a_list_flag_takes_its_values_and_repeats():
    assert _parse("--task", "a", "--task", "b").task == ["a", "b"]
    assert _parse("--task", "a", "b").task == ["a", "b"]
    assert _parse("--task").task == [] and _parse().task == []
    assert _parse("--task", "a", "--set", "task=[c]").task == ["c"]  # --set replaces


@pytest.mark.parametrize(("value", "indices"), [
    ("0,1, 2", [0, 1, 2]), ("", []), (3, [3]), ([4, 0], [4, 0]), ("all", list(range(10))), ("5,", [5]),
])
def test_indices_are_a_number_a_comma_list_a_list_or_all(value, indices):
    assert index_list(value, "tasks", 10) == indices


@pytest.mark.parametrize("value", ["0,x", "-1", [1, -2], [True], "all"])
def test_bad_indices_name_the_key(value):
    with pytest.raises(ConfigError, match="^tasks must be a whole number >= 0"):
        index_list(value, "tasks")  # `all` only where the command gives its size


def test_an_indices_flag_reads_a_comma_list_a_number_or_a_yaml_list():
    assert _parse("--tasks", "0,1").tasks == "0,1"
    assert _parse("--tasks", "3").tasks == 3 and _parse("--set", "tasks=[1, 2]").tasks == [1, 2]
    ns = vars(build_parser("p", "", _Cmd).parse_args(["--tasks", "all"]))
    assert resolve_command(_Cmd, ns).tasks == "all"


def test_a_bad_value_is_one_line_naming_the_key_and_exit_2(capsys):
    for argv in (["--steps", "0"], ["--set", "step=2"]):
        with pytest.raises(SystemExit) as e:
            _parse(*argv)
        err = capsys.readouterr().err
        assert e.value.code == 2 and err.count("\n") == 1 and err.startswith("etts x: error: ")
        assert "steps must be in [1, inf), got 0" in err or "unknown key 'step'; did you mean 'steps'?" in err


def test_the_trainers_module_re_exports_the_parser():
    import etts.command
    import etts.train.command

    for name in ("build_parser", "parse_command", "resolve_command"):
        assert getattr(etts.train.command, name) is getattr(etts.command, name)
