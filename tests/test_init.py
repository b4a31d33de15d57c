"""The `etts` package: its public names, and that importing it stays light."""

from __future__ import annotations

import subprocess
import sys

import pytest

import etts
from etts import protocols


def test_the_policy_config_and_protocols_are_exported():
    from etts.engine.strategies import EttsConfig
    from etts.engine.tts_policy import TTSPolicy

    assert etts.TTSPolicy is TTSPolicy and etts.EttsConfig is EttsConfig
    for name in ("Policy", "ReasoningPolicy", "ReasoningVerifier", "ActionVerifier", "FeedbackAdvisor", "Env"):
        assert getattr(etts, name) is getattr(protocols, name)
    assert set(etts.__all__) <= set(dir(etts))
    assert all(getattr(etts, name) is not None for name in etts.__all__)


def test_an_unknown_attribute_is_an_attribute_error():
    with pytest.raises(AttributeError, match="module 'etts' has no attribute 'TTSPolicies'"):
        _ = etts.TTSPolicies  # type: ignore[attr-defined]


def test_import_etts_imports_neither_the_engine_nor_heavy_packages():
    code = (
        "import sys, etts\n"
        "loaded = [m for m in ('etts.engine.tts_policy', 'etts.protocols', 'torch', 'transformers', 'mujoco', 'ray')"
        " if m in sys.modules]\n"
        "assert not loaded, loaded\n"
        "etts.TTSPolicy\n"
        "assert 'etts.engine.tts_policy' in sys.modules and 'torch' not in sys.modules\n"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stderr
