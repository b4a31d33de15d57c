"""The `etts` command line.

The dispatcher, and the argument parsing of `run`, `config`, `list` (`cli.eval`, `cli.run`), `report` (`cli.report`),
`serve` (`cli.serve`), `expert`, `data demos` and `eval oracle` (`cli.libero`) and `reasoning parse`
(`cli.reasoning`). Trainers, benchmarks (`etts.bench`) and data tools keep their `main` next to
their code, in the layer they belong to (docs/architecture.md). Subcommands are looked up in `COMMANDS` (name -> "module:function") and imported only when used,
so `etts list ...` stays light. Each target is `main(argv: list[str]) -> int`. Multi-word commands
(`bench env`, `train action-verifier`) are keys with a space.
"""

from __future__ import annotations

import importlib
import sys

COMMANDS: dict[str, tuple[str, str]] = {
    # name: ("module:function", one-line help)
    "run": ("etts.cli.eval:run_main", "run a config (default: configs/default.yaml) and print the table"),
    "config": ("etts.cli.eval:config_main", "print the resolved, validated config"),
    "list": ("etts.cli.eval:list_main", "list strategies|policies|verifiers|envs|configs"),
    "report": ("etts.cli.report:main", "write report.md + report.html for a run dir, or print one analysis (--paired, --plan-share)"),
    "recover": ("etts.eval.store.recover:recover_main", "copy a damaged store's readable episodes to a new run dir"),
    "bench runner": ("etts.bench.runner:main", "episodes/s of the local vs ray runner (JSON last line)"),
    "bench engine": ("etts.bench.engine:main", "engine overhead per decision on tabletop (JSON)"),
    "bench env": ("etts.bench.env:main", "env steps/s (JSON last line)"),
    "bench step": ("etts.bench.step:main", "where a control step's time goes, per component, for one arm (JSON last line)"),
    "expert": ("etts.cli.libero:expert_main", "scripted LIBERO expert success counts (JSON)"),
    "data demos": ("etts.cli.libero:demos_main", "write LIBERO expert demos (HDF5 + reasoning labels)"),
    "data spatial-examples": ("etts.train.spatial_examples:main", "render the spatial verifier prompt's few-shot examples"),
    "data liberoplus-assets": ("etts.envs.libero.plus_coverage:main", "which LIBERO-Plus tasks an asset tree covers (cached for etts list envs)"),
    "data action-pairs": ("etts.train.action_pairs:main", "policy-sampled action preference pairs at demo states"),
    "setup simpler": ("etts.envs.simpler.install:main", "make SimplerEnv's own interpreter (and CPU Vulkan rendering where needed)"),
    "serve": ("etts.cli.serve:main", "serve a config's TTSPolicy over openpi's websocket protocol"),
    "bench serve": ("etts.bench.serve:main", "served vs in-process latency per call (JSON last line)"),
    "reasoning parse": ("etts.cli.reasoning:parse_main", "parse raw VLA reasoning output to JSON fields"),
    "train action-verifier": ("etts.train.action_verifier:main", "train the reward-model action verifier (graded BT)"),
    "train calibrate-action-verifier": ("etts.train.calibration:main", "fit the action verifier's calibrated Ŝ_a on held-out pairs"),
    "train policy": ("etts.train.policy:main", "BC-train the embedded reasoning VLA on LIBERO demos (resumable)"),
    "train chunk-head": ("etts.train.chunk_head:main", "train the embedded policy's action-chunk head (policy frozen)"),
    "train reasoning-verifier": ("etts.train.reasoning_verifier:main", "train the tiny VLM reasoning verifier (yes/no CE)"),
    "train scene-action": ("etts.train.scene_action:main", "teach a reasoning VLA's action head the expert's actions at closed-loop states"),
    "train plan-grounding": ("etts.train.plan_grounding:main", "learn which plan an instruction asks for (paraphrase classifier)"),
    "train feedback": ("etts.train.feedback:main", "train the tiny VLM feedback advisor (critique LM)"),
    "eval verifier": ("etts.train.held_out:verifier_main", "held-out AUROC of a reasoning-verifier folder (JSON)"),
    "eval advisor": ("etts.train.held_out:advisor_main", "held-out critique accuracy of a feedback-advisor folder (JSON)"),
    "eval action-verifier": ("etts.train.held_out:action_verifier_main", "held-out pair accuracy and best-of-N of an action verifier (JSON)"),
    "eval action-verifiers": ("etts.train.held_out:action_verifiers_main", "several action verifiers on every state of a pairs file (JSON rows)"),
    "eval calibration": ("etts.train.held_out:calibration_main", "Markdown table of action-verifier calibrations"),
    "eval oracle": ("etts.cli.libero:oracle_main", "which LIBERO init states the oracles' expert takeover finishes: where they can judge (JSON)"),
    "bench verifier": ("etts.bench.verifier:main", "VLM verifier candidates/s: single, batched, prefix (JSON)"),
    "serve-vlm": ("etts.serve.vlm:main", "OpenAI-compatible chat-completions server for a local VLM (loopback)"),
}


#: The exit code of a command stopped by Ctrl-C (128 + SIGINT, as a shell reports it).
EXIT_INTERRUPTED = 130


def _usage() -> str:
    lines = ["usage: etts <command> [args]", "", "commands:"]
    for name, (_, help_) in sorted(COMMANDS.items()):
        lines.append(f"  {name:<24} {help_}")
    return "\n".join(lines)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit code."""
    argv = list(sys.argv[1:] if argv is None else argv)
    if not argv or argv[0] in ("-h", "--help", "help"):
        print(_usage())
        return 0
    if argv[0] in ("-V", "--version"):
        from etts import __version__

        print(__version__)
        return 0
    for width in (2, 1):
        name = " ".join(argv[:width])
        if len(argv) >= width and name in COMMANDS:
            target = COMMANDS[name][0]
            rest = argv[width:]
            break
    else:
        groups = sorted({k.split()[0] for k in COMMANDS})
        sub = sorted(k for k in COMMANDS if k.split()[0] == argv[0])
        if sub:
            print(f"etts {argv[0]}: expected one of: {', '.join(s.split(' ', 1)[1] for s in sub)}", file=sys.stderr)
        else:
            print(f"etts: unknown command {argv[0]!r} (commands: {', '.join(groups)})", file=sys.stderr)
        return 2
    mod_name, fn_name = target.split(":")
    try:
        fn = getattr(importlib.import_module(mod_name), fn_name)
        return int(fn(rest) or 0)
    except KeyboardInterrupt:  # Ctrl-C: one line, the shell's code for SIGINT, no traceback
        print("\netts: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
