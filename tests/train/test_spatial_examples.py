"""The shipped few-shot examples of the spatial prompt are what `etts data spatial-examples` renders."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from PIL import Image

from etts.weights import resolve


def test_shipped_examples_are_small_pngs_listed_in_the_manifest():
    root = resolve("etts:assets/spatial_examples")
    items = json.loads(Path(root, "examples.json").read_text())
    assert [e["answer"] for e in items] == ["yes", "yes", "no"]
    for e in items:
        with Image.open(f"{root}/{e['image']}") as im:
            assert im.format == "PNG" and im.size == (224, 224)


@pytest.mark.sim
@pytest.mark.slow
def test_the_command_recreates_the_shipped_examples(tmp_path):
    from etts.train.spatial_examples import main

    assert main(["--out", str(tmp_path)]) == 0
    root = resolve("etts:assets/spatial_examples")
    shipped = json.loads(Path(root, "examples.json").read_text())
    assert json.loads((tmp_path / "examples.json").read_text()) == shipped
    for e in shipped:
        a = np.asarray(Image.open(tmp_path / e["image"]), dtype=np.int16)
        b = np.asarray(Image.open(f"{root}/{e['image']}"), dtype=np.int16)
        assert np.abs(a - b).mean() < 2.0  # the same scene and trace (renderers may differ by a few levels)
