"""etts: Embodied Test-Time Scaling for reasoning Vision-Language-Action policies.

Importing this package is cheap: it never imports torch, transformers, vllm, mujoco or ray. The
records below are imported eagerly; the policy, the E-TTS config and the protocols on first use::

    import etts
    policy = etts.load_policy("default", arm="etts_grounded_zero_shot")  # a preset's arm, built (etts.spec.build)
    policy = etts.TTSPolicy(...)            # etts.engine.tts_policy
    etts.EttsConfig(reasoning_samples=4)    # etts.engine.strategies
    isinstance(my_vla, etts.ReasoningPolicy)  # etts.protocols
"""

from __future__ import annotations

import importlib
from typing import TYPE_CHECKING, Any

from etts.types import (
    Candidate,
    Decision,
    FeedbackRecord,
    HistoryEntry,
    JointPair,
    Observation,
    Prompt,
    Reasoning,
    StepRecord,
    StepResult,
    TaskSpec,
)

if TYPE_CHECKING:
    from etts.engine.strategies import EttsConfig
    from etts.engine.tts_policy import TTSPolicy
    from etts.protocols import (
        ActionVerifier,
        Env,
        FeedbackAdvisor,
        Policy,
        ReasoningPolicy,
        ReasoningVerifier,
    )
    from etts.spec.build import load_policy

__version__ = "0.1.0"

#: public name -> the module it lives in, imported on first attribute access
_LAZY = {
    "TTSPolicy": "etts.engine.tts_policy",
    "load_policy": "etts.spec.build",
    "EttsConfig": "etts.engine.strategies",
    "Policy": "etts.protocols",
    "ReasoningPolicy": "etts.protocols",
    "ReasoningVerifier": "etts.protocols",
    "ActionVerifier": "etts.protocols",
    "FeedbackAdvisor": "etts.protocols",
    "Env": "etts.protocols",
}


def __getattr__(name: str) -> Any:
    if name in _LAZY:
        value = getattr(importlib.import_module(_LAZY[name]), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'etts' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_LAZY))

__all__ = [
    "ActionVerifier",
    "Candidate",
    "Decision",
    "Env",
    "EttsConfig",
    "FeedbackAdvisor",
    "FeedbackRecord",
    "HistoryEntry",
    "JointPair",
    "Observation",
    "Policy",
    "Prompt",
    "Reasoning",
    "ReasoningPolicy",
    "ReasoningVerifier",
    "StepRecord",
    "StepResult",
    "TTSPolicy",
    "TaskSpec",
    "__version__",
    "load_policy",
]
