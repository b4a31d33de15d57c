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


def test_product_presets_reference_only_shipped_weights():
    """Every model a top-level preset names (checkpoint, model, path) is a shipped `etts:` file,
    so `etts run <preset>` works on a fresh install; experiments take theirs on the command line."""
    from etts.config import to_dict
    from etts.presets import grouped
    from etts.spec.plan import load_plan

    def models(d, key=""):
        if isinstance(d, dict):
            for k, v in d.items():
                yield from models(v, f"{key}.{k}" if key else k)
        elif isinstance(d, str) and key.rsplit(".", 1)[-1] in ("checkpoint", "model", "path") and d:
            yield key, d

    seen = set()
    for name, _ in grouped()[""]:
        for arm, cfg in load_plan(name).arms.items():
            for key, value in models(to_dict(cfg)):
                if value.startswith("tiny:") or ("/" not in value and ":" not in value):
                    continue  # a tiny random model, or a hub-style name the user replaces
                assert value.startswith("etts:weights/"), f"{name}/{arm}: {key} = {value!r}"
                assert Path(resolve(value)).exists(), f"{name}/{arm}: {key} = {value!r}"
                seen.add(value)
    assert "etts:weights/libero_goal/policy" in seen and "etts:weights/policy" in seen
