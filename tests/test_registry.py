from __future__ import annotations

import subprocess
import sys
from dataclasses import dataclass

import pytest

from etts.config import ComponentConfig
from etts.registry import POLICIES, STRATEGIES, Registry, RegistryError


def test_get_suggests_close_names():
    with pytest.raises(RegistryError, match="unknown strategy 'bestofn'; did you mean 'best_of_n'"):
        STRATEGIES.get("bestofn")


def test_duplicate_registration_refused():
    reg: Registry = Registry("thing")

    @reg.register("a")
    @dataclass
    class A(ComponentConfig):
        pass

    with pytest.raises(RegistryError, match="already registered"):

        @reg.register("a")
        @dataclass
        class B(ComponentConfig):
            pass


def test_builtins_registered():
    assert {"etts", "base", "best_of_n", "robomonkey"} <= set(STRATEGIES.names())
    assert "tabletop_scripted" in POLICIES


HEAVY = ["torch", "transformers", "vllm", "mujoco", "ray", "robosuite", "libero"]


def test_import_and_list_stay_light():
    code = (
        "import sys, etts, etts.registry as r, etts.spec.plan, etts.cli.eval as c\n"
        "for reg in (r.STRATEGIES, r.POLICIES, r.REASONING_VERIFIERS, r.ACTION_VERIFIERS, r.ADVISORS, r.ENVS):\n"
        "    reg.names()\n"
        "for k in ('strategies', 'policies', 'verifiers', 'envs', 'configs'):\n"
        "    c.list_main([k])\n"
        f"bad = [m for m in {HEAVY!r} if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr


def test_a_broken_plugin_is_logged_by_name_and_the_others_still_load(tmp_path, monkeypatch, caplog):
    import logging

    from etts.registry import load_plugins

    dist = tmp_path / "etts_test_plugins-0.1.dist-info"
    dist.mkdir()
    (dist / "METADATA").write_text("Metadata-Version: 2.1\nName: etts-test-plugins\nVersion: 0.1\n")
    (dist / "entry_points.txt").write_text(
        "[etts_test.plugins]\nbroken = etts_test_broken_plugin\ngood = etts_test_good_plugin\n")
    (tmp_path / "etts_test_broken_plugin.py").write_text("raise ImportError('needs libfoo')\n")
    (tmp_path / "etts_test_good_plugin.py").write_text("LOADED = True\n")
    monkeypatch.syspath_prepend(str(tmp_path))
    with caplog.at_level(logging.WARNING, logger="etts.registry"):
        assert load_plugins("etts_test.plugins") == ["broken"]
    assert "etts plugin 'broken' (etts_test_broken_plugin) failed to load: ImportError: needs libfoo" in caplog.text
    assert sys.modules["etts_test_good_plugin"].LOADED
