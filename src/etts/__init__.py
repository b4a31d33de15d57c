"""etts: Embodied Test-Time Scaling for reasoning Vision-Language-Action policies.

Importing this package is cheap: it never imports torch, transformers, vllm, mujoco or ray.
"""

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

__version__ = "0.1.0"

__all__ = [
    "Candidate",
    "Decision",
    "FeedbackRecord",
    "HistoryEntry",
    "JointPair",
    "Observation",
    "Prompt",
    "Reasoning",
    "StepRecord",
    "StepResult",
    "TaskSpec",
    "__version__",
]
