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
        "import sys, etts, etts.registry as r, etts.eval.spec, etts.eval.cli as c\n"
        "for reg in (r.STRATEGIES, r.POLICIES, r.REASONING_VERIFIERS, r.ACTION_VERIFIERS, r.ADVISORS, r.ENVS):\n"
        "    reg.names()\n"
        "for k in ('strategies', 'policies', 'verifiers', 'envs', 'configs'):\n"
        "    c.list_main([k])\n"
        f"bad = [m for m in {HEAVY!r} if m in sys.modules]\n"
        "assert not bad, bad\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
