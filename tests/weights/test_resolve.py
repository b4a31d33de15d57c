from pathlib import Path

import pytest

import etts
from etts.weights import resolve


def test_plain_paths_and_hub_names_pass_through():
    assert resolve("runs/x") == "runs/x"
    assert resolve("Qwen/Qwen2.5-VL-7B-Instruct") == "Qwen/Qwen2.5-VL-7B-Instruct"
    assert resolve("tiny:64") == "tiny:64"


def test_etts_scheme_points_into_the_installed_package():
    pkg = Path(etts.__file__).resolve().parent
    assert resolve("etts:configs/default.yaml") == str(pkg / "configs" / "default.yaml")


def test_missing_shipped_file_names_what_ships():
    with pytest.raises(FileNotFoundError, match="shipped weights"):
        resolve("etts:weights/no_such_model")
