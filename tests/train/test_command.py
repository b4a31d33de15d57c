"""The trainers' command line: typed flags, `--config`, `--set`, errors naming the key, the saved config."""

from __future__ import annotations

import json

import pytest

from etts.config import ConfigError
from etts.train.action_pairs import ActionPairsConfig
from etts.train.action_verifier import ActionVerifierCommand, main
from etts.train.calibration import CalibrationConfig
from etts.train.chunk_head import ChunkHeadConfig
from etts.train.command import build_parser, load_config, parse_command, resolve_command, save_config
from etts.train.feedback import FBTrainConfig
from etts.train.policy import PolicyTrainConfig
from etts.train.reasoning_verifier import RVTrainConfig
from tests.train.util import random_demo_file

AV = "etts train action-verifier"
REQ = ("data", "out")


def _av(*argv: str) -> ActionVerifierCommand:
    return parse_command(AV, "", ActionVerifierCommand, ["--data", "d.npz", "--out", "o", *argv], required=REQ)


@pytest.mark.parametrize(("argv", "value"), [
    (["--eval-train", "false"], False), (["--eval-train", "False"], False), (["--eval-train", "no"], False),
    (["--eval-train", "true"], True), (["--eval-train"], True), ([], True), (["--set", "eval_train=false"], False),
])
def test_a_bool_flag_reads_false_as_false(argv, value):
    assert _av(*argv).eval_train is value


def test_flags_keep_their_types_and_lists():
    cfg = _av("--epochs", "2", "--lr", "5e-3", "--max-seconds", "1e9", "--finetune", "head", "--low", "-1", "-1",
              "--high", "1", "1", "--best-of", "--backbone", "tiny:32")
    assert (cfg.epochs, cfg.lr, cfg.max_seconds, cfg.finetune) == (2, 5e-3, 1e9, "head")
    assert cfg.low == [-1.0, -1.0] and cfg.high == [1.0, 1.0] and cfg.best_of == [] and cfg.data == ["d.npz"]
    assert isinstance(cfg.lr, float) and cfg.backbone == "tiny:32"
    assert _av().best_of == [4, 8] and _av().low is None


def test_bad_values_and_keys_name_the_key_and_the_allowed_values(capsys):
    for argv, message in [
        (["--finetune", "lorra"], "finetune must be one of 'head', 'lora', 'full', got 'lorra'; did you mean 'lora'?"),
        (["--eval-train", "maybe"], "eval_train must be true or false, got 'maybe'"),
        (["--epochs", "two"], "epochs must be an integer, got 'two'"),
        (["--set", "lrr=0.1"], "unknown key 'lrr'; did you mean 'lr'? (allowed: alpha, backbone,"),
    ]:
        with pytest.raises(SystemExit) as e:
            _av(*argv)
        assert e.value.code == 2 and message in capsys.readouterr().err, argv
    with pytest.raises(SystemExit):
        parse_command(AV, "", ActionVerifierCommand, ["--epochs", "1"], required=REQ)
    assert "missing required setting(s): --data, --out" in capsys.readouterr().err


def test_a_yaml_file_then_flags_then_set(tmp_path):
    f = tmp_path / "av.yaml"
    f.write_text("data: [a.npz, b.npz]\nout: run\nepochs: 5\nlr: 0.01\nfinetune: full\n")
    cfg = parse_command(AV, "", ActionVerifierCommand, ["--config", str(f), "--epochs", "6", "--set", "epochs=7",
                                                        "--lr", "0.02"], required=REQ)
    assert (cfg.data, cfg.out, cfg.epochs, cfg.lr, cfg.finetune) == (["a.npz", "b.npz"], "run", 7, 0.02, "full")
    f.write_text("data: [a.npz]\nout: run\nepoch: 5\n")
    with pytest.raises(ConfigError, match="unknown key 'epoch'; did you mean 'epochs'"):
        resolve_command(ActionVerifierCommand, {"_config": str(f)}, REQ)


@pytest.mark.parametrize("cls", [ActionVerifierCommand, PolicyTrainConfig, RVTrainConfig, FBTrainConfig,
                                 CalibrationConfig, ActionPairsConfig, ChunkHeadConfig])
def test_every_trainer_config_round_trips_through_its_saved_yaml(cls, tmp_path):
    ns = vars(build_parser("p", "", cls).parse_args(["--seed", "3", "--out", str(tmp_path / "o")]))
    cfg = resolve_command(cls, ns)
    path = save_config(cfg, tmp_path)
    assert load_config(cls, tmp_path) == cfg and load_config(cls, path).seed == 3


def test_the_trainer_saves_its_resolved_config_next_to_the_checkpoint(tmp_path, capsys):
    demo = random_demo_file(tmp_path)
    out = tmp_path / "av"
    argv = ["--data", str(demo), "--out", str(out), "--backbone", "tiny:32", "--epochs", "1", "--finetune", "head",
            "--candidates", "4", "--low", "-1", "-1", "-1", "--high", "1", "1", "1", "--eval-train", "false",
            "--best-of"]
    assert main(argv) == 0
    saved = load_config(ActionVerifierCommand, out)
    assert saved == _av_from(argv) and saved.eval_train is False and saved.low == [-1.0, -1.0, -1.0]
    metrics = json.loads((out / "train_metrics.json").read_text())
    assert metrics["train_acc"][-1] != metrics["train_acc"][-1]  # NaN: the training accuracy was not computed
    capsys.readouterr()


def _av_from(argv: list[str]) -> ActionVerifierCommand:
    return parse_command(AV, "", ActionVerifierCommand, argv, required=REQ)


TRAINERS = {
    "train policy": PolicyTrainConfig, "train reasoning-verifier": RVTrainConfig, "train feedback": FBTrainConfig,
    "train action-verifier": ActionVerifierCommand, "train calibrate-action-verifier": CalibrationConfig,
    "data action-pairs": ActionPairsConfig, "train chunk-head": ChunkHeadConfig,
}


def _documented() -> list[tuple[str, list[str]]]:
    from tests.test_docs import DOCS, code_of, etts_commands

    out = []
    for doc in DOCS:
        for line in code_of(doc.read_text()):
            for words in etts_commands(line):
                name = " ".join(words[:2])
                args = words[2:]
                args = args[: next((k for k, a in enumerate(args) if a.startswith("[")), len(args))]  # [optional ...]
                if name in TRAINERS and len(args) > 1:  # a command, not a name in prose (`... --suite`)
                    out.append((name, args))
    return out


def test_every_documented_training_command_parses_as_written():
    found = _documented()
    assert {n for n, _ in found} == set(TRAINERS)
    for name, argv in found:
        ns = vars(build_parser(name, "", TRAINERS[name]).parse_args(argv))
        ns.pop("_config", None)  # a placeholder file (`RUN/train_config.yaml`); files are tested above
        resolve_command(TRAINERS[name], ns)  # flags exist and values have their types (required ones not checked)


def test_every_training_command_prints_its_help():
    """A knob doc with a literal % must not break argparse's %-formatted help."""
    from etts.cli import main

    for name in TRAINERS:
        with pytest.raises(SystemExit) as e:
            main([*name.split(), "--help"])
        assert e.value.code in (0, None), name
