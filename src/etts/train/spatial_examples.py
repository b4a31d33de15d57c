"""The few-shot examples of the spatial (MolmoAct) verifier prompt, rendered from LIBERO scenes.

    etts data spatial-examples --out src/etts/assets/spatial_examples

The paper's spatial prompt shows three examples, two well-aligned traces (answer "yes") and a
misaligned one ("no"), drawn on observations of the evaluation environment. Each example here is
a LIBERO-Object scene at a bundled init state with an end-effector trace drawn in the prompt's
blue-to-red gradient (`etts.verifiers.overlay`): from the gripper to above the object named in
the task, down to it, up again and over the basket (yes), or the same path to the object farthest from it (no).
Points are the projections of privileged 3-D positions through the agentview camera model;
they are drawn once, as files, and never computed at test time. The folder gets the PNGs and an
`examples.json` listing (instruction, image, answer), which `SpatialExample`s read.
"""

from __future__ import annotations

import json
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from etts.config import knob
from etts.train.command import parse_command

#: (suite task index, init state, answer): two aligned traces, then a misaligned one, as in the paper.
EXAMPLES: tuple[tuple[int, int, str], ...] = ((0, 0, "yes"), (1, 0, "yes"), (2, 0, "no"))
MANIFEST = "examples.json"


def trace_points(obs: Any, obj: str, place: str, camera: str = "agentview", coord_size: int = 256) -> list[list[int]]:
    """Pixel points (in `coord_size` coordinates) of gripper → above `obj` → `obj` → lifted → above `place`."""
    objs = obs.privileged["objects"]
    eef = np.asarray(obs.privileged["eef_pos"], np.float64)
    grasp = np.asarray(objs[obj]["pos"], np.float64)
    drop = np.asarray(objs[place]["pos"], np.float64)
    up = np.array([0.0, 0.0, 0.12])
    path = np.stack([eef, grasp + up, grasp, grasp + up, drop + up + np.array([0.0, 0.0, 0.05])])
    cam = obs.cameras[camera]
    h, w = obs.images[camera].shape[:2]
    uv = cam.project(path)
    return [[round(float(u) * coord_size / w), round(float(v) * coord_size / h)] for u, v in uv]


def render_example(env: Any, task_index: int, init: int, answer: str, suite: str, size: int) -> tuple[str, np.ndarray]:
    """(instruction, RGB image with the trace drawn) of one example."""
    from etts.verifiers.overlay import draw_visual_prompt

    obs = env.reset(f"{suite}/{task_index}", init, 0)
    p = obs.privileged
    obj, place = p["obj_of_interest"][0], p["obj_of_interest"][-1]
    if answer == "no":  # the same motion to the wrong object: the movable object farthest from the right one
        others = [n for n, o in p["objects"].items() if n not in (obj, place) and not o["fixture"]]
        target = np.asarray(p["objects"][obj]["pos"])
        obj = max(others, key=lambda n: float(np.linalg.norm(np.asarray(p["objects"][n]["pos"]) - target)))
    points = trace_points(obs, obj, place)
    image = np.asarray(obs.images["agentview"])
    if image.shape[0] != size:
        from PIL import Image

        image = np.asarray(Image.fromarray(image).resize((size, size), Image.Resampling.BICUBIC))
    return obs.instruction, draw_visual_prompt(image, {"points": points})


def write_examples(out: str | Path, size: int = 224, suite: str = "libero_object",
                   examples: tuple[tuple[int, int, str], ...] = EXAMPLES) -> Path:
    """Renders `examples` into `out` (PNGs + `examples.json`); returns the manifest path."""
    from PIL import Image

    from etts.envs.libero import LiberoConfig

    root = Path(out)
    root.mkdir(parents=True, exist_ok=True)
    env = LiberoConfig(suite=suite, image_size=size).build()
    items = []
    try:
        for k, (task, init, answer) in enumerate(examples, 1):
            instruction, image = render_example(env, task, init, answer, suite, size)
            name = f"example_{k}_{answer}.png"
            Image.fromarray(image).save(root / name, optimize=True)
            items.append({"instruction": instruction, "image": name, "answer": answer,
                          "source": f"{suite}/{task} init state {init}"})
    finally:
        env.close()
    manifest = root / MANIFEST
    manifest.write_text(json.dumps(items, indent=2) + "\n")
    return manifest


@dataclass
class SpatialExamplesConfig:
    """`etts data spatial-examples` (flags, `--config FILE.yaml` or `--set`)."""

    out: str = knob("", doc="folder for the PNGs and examples.json")
    size: int = knob(224, ge=16, doc="image height and width (px)")
    suite: str = "libero_object"


def main(argv: list[str]) -> int:
    """`etts data spatial-examples`."""
    args = parse_command("etts data spatial-examples",
                         "render the spatial verifier prompt's few-shot examples from LIBERO scenes", SpatialExamplesConfig,
                         argv, required=("out",))
    print(write_examples(args.out, args.size, args.suite))
    return 0
