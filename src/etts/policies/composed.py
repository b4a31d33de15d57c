"""`composed`: a planner writes the subtask (the reasoning), a language-conditioned actor acts on it.

This is how π0/π0.5-style and other action-only VLAs get reasoning scaling: M subtask texts are
sampled from a planner VLM (`text` reasoning format, its feedback prompt when the `Prompt`
carries feedback) and each is scored by the reasoning verifier; N actions are sampled from the
actor prompted with the subtask. Planners are registered in `PLANNERS`:

- `fixed`: the instruction itself (or one of a fixed list of subtasks): no planner model.
- `backend`: any VLM engine of `etts.backends` (`transformers`, `vllm`, `openai`-compatible
  server), the same engines the verifiers use.
- `hf`: a transformers chat VLM loaded directly (`AutoModelForImageTextToText` + chat template).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal, Protocol, runtime_checkable

import numpy as np

from etts.backends.config import VLMBackendConfig
from etts.config import ComponentConfig, knob
from etts.policies import _hf
from etts.policies.base import PolicyConfig
from etts.protocols import ReasoningPolicy
from etts.reasoning.text import TEXT
from etts.registry import POLICIES, Registry
from etts.types import Observation, Prompt, Reasoning

PLANNERS: Registry = Registry("planner")


@runtime_checkable
class Planner(Protocol):
    """Writes candidate subtasks for an observation and (feedback-augmented) prompt."""

    def sample_subtasks(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[str]: ...


@runtime_checkable
class TextGenerator(Protocol):
    """The minimal VLM-engine surface a planner needs (what `etts.backends` engines should offer)."""

    def generate(
        self, images: Sequence[np.ndarray], prompt: str, n: int, temperature: float, rng: np.random.Generator
    ) -> list[str]: ...


@dataclass
class PlannerConfig(ComponentConfig):
    """Base of planner configs: `planner: {type: fixed|hf, ...}`."""

    registry = PLANNERS

    def build(self, **context: Any) -> Planner:  # pragma: no cover - abstract
        raise NotImplementedError


@PLANNERS.register("fixed")
@dataclass
class FixedPlannerConfig(PlannerConfig):
    """No planner model: the subtask is the instruction, or drawn uniformly from `subtasks`."""

    subtasks: list[str] = field(default_factory=list)

    def build(self, **context: Any) -> FixedPlanner:
        return FixedPlanner(self.subtasks)


class FixedPlanner:
    """Returns the instruction (or draws from a fixed subtask list)."""

    def __init__(self, subtasks: Sequence[str] = ()) -> None:
        self.subtasks = list(subtasks)

    def sample_subtasks(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[str]:
        if not self.subtasks:
            return [prompt.instruction] * n
        return [self.subtasks[int(i)] for i in rng.integers(0, len(self.subtasks), size=n)]


@PLANNERS.register("hf")
@dataclass
class HFPlannerConfig(PlannerConfig):
    """A transformers chat VLM as the planner.

    Attributes:
        checkpoint: hub id or local folder.
        camera: observation image shown to the planner (null: the first).
        temperature: sampling temperature for subtasks.
        max_new_tokens: generation limit per subtask.
    """

    checkpoint: str = "Qwen/Qwen2.5-VL-3B-Instruct"
    camera: str | None = None
    device: str = "auto"
    dtype: Literal["bfloat16", "float16", "float32"] = "bfloat16"
    temperature: float = knob(1.0, ge=0.0)
    max_new_tokens: int = knob(48, ge=1)
    trust_remote_code: bool = False

    def build(self, **context: Any) -> HFPlanner:
        model, processor = _hf.load_model(
            self.checkpoint, dtype=self.dtype, device=self.device, trust_remote_code=self.trust_remote_code
        )
        return HFPlanner(self, model, processor)


class HFPlanner:
    """Samples subtasks from a chat VLM with the `text` format's prompts; keeps the first line."""

    def __init__(self, config: HFPlannerConfig, model: Any, processor: Any) -> None:
        self.config, self.model, self.processor = config, model, processor
        self.tokenizer = _hf.tokenizer_of(processor)

    def sample_subtasks(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[str]:
        image = obs.images[self.config.camera] if self.config.camera else obs.image
        inputs, _ = _hf.chat_inputs(self.processor, self.model, [image], TEXT.render(prompt), image_in_chat=True)
        _hf.seed_from(rng)
        outs = _hf.sample(
            self.model, inputs, n, temperature=self.config.temperature,
            max_new_tokens=self.config.max_new_tokens, batched=True,
        )
        texts = [self.tokenizer.decode(ids, skip_special_tokens=True).strip() for ids in outs]
        return [t.splitlines()[0].strip() if t else "" for t in texts]


@PLANNERS.register("backend")
@dataclass
class BackendPlannerConfig(PlannerConfig):
    """Any `etts.backends` VLM engine as the planner: `backend: {type: transformers|vllm|openai, ...}`.

    Attributes:
        backend: the engine config (built engines with identical configs are shared, so a planner
            and a verifier naming the same model load it once).
        camera: observation image shown to the planner (null: the first).
        temperature: sampling temperature for subtasks.
        max_new_tokens: generation limit per subtask.
    """

    backend: VLMBackendConfig = field(default_factory=lambda: _transformers_backend())
    camera: str | None = None
    temperature: float = knob(1.0, ge=0.0)
    max_new_tokens: int = knob(48, ge=1)

    def build(self, **context: Any) -> BackendPlanner:
        return BackendPlanner(self, self.backend.build())


def _transformers_backend() -> VLMBackendConfig:
    from etts.backends.config import TransformersBackendConfig

    return TransformersBackendConfig()


class BackendPlanner:
    """Samples subtasks through a `VLMBackend`: n copies of one conversation in one call."""

    def __init__(self, config: BackendPlannerConfig, engine: Any) -> None:
        self.config, self.engine = config, engine

    def sample_subtasks(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[str]:
        from etts.backends.base import user

        image = obs.images[self.config.camera] if self.config.camera else obs.image
        conv = [user(image, TEXT.render(prompt))]
        seed = int(rng.integers(2**31 - 1))
        texts = self.engine.generate([conv] * n, self.config.max_new_tokens, self.config.temperature, seed)
        return [t.strip().splitlines()[0].strip() if t.strip() else "" for t in texts]


def _default_actor() -> PolicyConfig:
    from etts.policies.openpi import OpenPIConfig

    return OpenPIConfig()


@POLICIES.register("composed")
@dataclass
class ComposedConfig(PolicyConfig):
    """A planner plus a language-conditioned actor policy.

    Attributes:
        planner: writes the subtask text (`fixed`, `backend`, `hf`).
        actor: any registered policy whose actions follow its prompt (`openpi`, ...).
        actor_prompt: what the actor is prompted with: the `subtask` (π0.5's low-level prompt)
            or the original `instruction` (the subtask then only steers selection).
    """

    planner: PlannerConfig = field(default_factory=FixedPlannerConfig)
    actor: PolicyConfig = field(default_factory=_default_actor)
    actor_prompt: Literal["subtask", "instruction"] = "subtask"

    def build(self, **context: Any) -> ComposedPolicy:
        actor = self.actor.build(**{**context, "role": "actor"})  # adapters with a planner return the bare actor
        return ComposedPolicy(self.planner.build(**context), actor, self.actor_prompt)


class ComposedPolicy:
    """Implements `etts.protocols.ReasoningPolicy` from a `Planner` and an actor policy."""

    reasoning_format = "text"

    def __init__(self, planner: Planner, actor: ReasoningPolicy, actor_prompt: str = "subtask") -> None:
        self.planner, self.actor, self.actor_prompt = planner, actor, actor_prompt

    @property
    def action_dim(self) -> int:
        """The actor's action dimension (a remote actor learns it from its first reply)."""
        return self.actor.action_dim

    @action_dim.setter
    def action_dim(self, value: int) -> None:
        self.actor.action_dim = value

    def reset(self) -> None:
        self.actor.reset()

    def sample_reasoning(self, obs: Observation, prompt: Prompt, n: int, rng: np.random.Generator) -> list[Reasoning]:
        return [TEXT.parse(s) for s in self.planner.sample_subtasks(obs, prompt, n, rng)]

    def sample_actions(
        self, obs: Observation, prompt: Prompt, reasoning: Reasoning, n: int, rng: np.random.Generator
    ) -> np.ndarray:
        subtask = str(reasoning.fields.get("subtask") or prompt.instruction)
        text = subtask if self.actor_prompt == "subtask" else prompt.instruction
        return self.actor.sample_actions(obs, Prompt(text), reasoning, n, rng)
