"""The bundled configs (`configs/`), grouped as `etts list configs` shows them.

Top-level files are the product presets (`default`, `libero_object_full`, `tabletop`, ...). Each
folder is a group whose configs are named `<group>/<name>`: `components/` are the blocks of env,
models and default strategy that presets include (no arms), `strategies/` and `ablations/` are
fragments merged into arms, `policies/` the grounded policies and judges merged into arms,
`sweeps/` the paper's parameter analyses, and `experiments/` the studies of docs/experiments
(runnable, but not part of the product's default surface).
"""

from __future__ import annotations

import re
from pathlib import Path

from etts.config import BUNDLED_DIR

#: group folder -> what its configs are, in listing order; other folders are listed after these
GROUPS: dict[str, str] = {
    "components": "env, models and default strategy of a setting, included by presets (`include: components/NAME.yaml`)",
    "strategies": "strategy presets, merged into an arm (`include: [strategies/NAME]`)",
    "ablations": "the paper's ablation rows, merged into an arm",
    "policies": "policy and judge presets, merged into an arm (`include: [policies/NAME]`)",
    "sweeps": "the paper's parameter analyses (tabletop)",
    "experiments": "studies behind docs/experiments/ (run as `etts run experiments/NAME`)",
    "gpu": "the paper's models from a model hub, for a GPU machine (run as `etts run gpu/NAME`)",
}


def summary_line(path: Path, width: int = 110) -> str:
    """A config's one-line description: the first sentence of its leading comment, cut at `width`."""
    lines = []
    for ln in path.read_text().splitlines():
        if not ln.startswith("#"):
            break
        lines.append(ln[1:].strip())
    text = " ".join(" ".join(lines).split())
    m = re.search(r"(?<=\.)\s", text)
    first = text[: m.start()] if m else text
    return first if len(first) <= width else first[: width - 1].rstrip() + "…"


def grouped(root: Path = BUNDLED_DIR) -> dict[str, list[tuple[str, Path]]]:
    """`group -> [(name, path)]`; group `""` holds the product presets at the top level."""
    out: dict[str, list[tuple[str, Path]]] = {"": []}
    for path in sorted(root.rglob("*.yaml")):
        rel = path.relative_to(root)
        group = rel.parts[0] if len(rel.parts) > 1 else ""
        out.setdefault(group, []).append((str(rel.with_suffix("")), path))
    order = ["", *[g for g in GROUPS if g in out], *sorted(g for g in out if g and g not in GROUPS)]
    return {g: out[g] for g in order}


def format_list(root: Path = BUNDLED_DIR) -> str:
    """The text of `etts list configs`: product presets first, then each group under its heading."""
    lines: list[str] = []
    for group, items in grouped(root).items():
        lines.append("presets:" if not group else f"\n{group}/: {GROUPS.get(group, '')}".rstrip(": "))
        lines += [f"  {name:<36} {summary_line(path)}" for name, path in items]
    return "\n".join(lines)
