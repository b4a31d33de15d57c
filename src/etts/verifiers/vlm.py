"""The VLM reasoning verifier V_c and the VLM feedback advisor F, over any engine in `backends/`.

V_c asks the paper's yes/no question (appendix "Reasoning Verifier") about each reasoning trace,
with the last K executed pairs and their observations, and scores it with P(yes). E-CoT/ER-1
style traces use the textual/multimodal prompt, with the trace's boxes and points drawn on the
current observation as a visual prompt; MolmoAct traces use the spatial prompt, where the
trace drawn on the image is the reasoning. F writes feedback with the paper's feedback prompt.

Engine answers without a yes/no token score P(yes) = 0 with ok False (`Scores`): the engine puts
the flag and its note on the candidates, so the results store keeps them. Empty or garbage
feedback is "" (the engine records it as unusable). Both are also kept in `records` (recent ones).
"""

from __future__ import annotations

from collections import deque
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any, Literal

import numpy as np

from etts.backends.base import BackendError, Message, VLMBackend
from etts.backends.config import TransformersBackendConfig, VLMBackendConfig
from etts.config import knob
from etts.reasoning import prompts as P
from etts.reasoning.feedback import clean_feedback
from etts.registry import ADVISORS, REASONING_VERIFIERS
from etts.types import HistoryEntry, Observation, Reasoning, Rejected, Scores
from etts.verifiers.base import AdvisorConfig, ReasoningVerifierConfig
from etts.verifiers.overlay import draw_visual_prompt, has_visual_prompt
from etts.weights import resolve

SPATIAL_FORMATS = ("molmoact",)


@dataclass
class SpatialExample:
    """A few-shot example of the spatial prompt: an image with a trace drawn on it."""

    instruction: str
    image: str = knob("", doc="path to an RGB image file (`etts:assets/...` for shipped ones)")
    answer: Literal["yes", "no"] = "yes"


SHIPPED_EXAMPLES = "etts:assets/spatial_examples"


def shipped_examples() -> list[SpatialExample]:
    """The three examples shipped with the package (`etts data spatial-examples` renders them):
    two well-aligned traces and a misaligned one on LIBERO-Object scenes, as in the paper."""
    import json
    from pathlib import Path

    root = Path(resolve(SHIPPED_EXAMPLES))
    items = json.loads((root / "examples.json").read_text())
    return [SpatialExample(e["instruction"], f"{SHIPPED_EXAMPLES}/{e['image']}", e["answer"]) for e in items]


def format_action(action: np.ndarray) -> str:
    """Compact text of an action (the first step of a chunk)."""
    a = np.asarray(action, dtype=np.float64)
    a = a[0] if a.ndim > 1 else a
    return "[" + ", ".join(f"{v:.3f}" for v in a.ravel()) + "]"


def build_user_message(text: str, images: Sequence[np.ndarray]) -> Message:
    """Interleaves a prompt filled with `prompts.IMAGE` markers with `images`, in order."""
    parts: list[str | np.ndarray] = []
    it = iter(images)
    for piece in P.split_images(text):
        parts.append(next(it) if piece is None else piece)
    if next(it, None) is not None:
        raise ValueError("more images than image markers in the prompt")
    return Message("user", tuple(parts))


def history_block(history: Sequence[HistoryEntry], max_chars: int) -> str:
    """The `{history_context}` text: each executed pair of H_t, oldest first ("" when empty)."""
    if not history:
        return ""
    return "**Recent Action History:**\n" + "".join(
        f"Step {h.step}: Reasoning: {P.sanitize(h.pair.reasoning.text)[:max_chars]}\nAction: {format_action(h.pair.action)}\n"
        for h in history
    )


class _Recorder:
    def __init__(self, size: int = 1000) -> None:
        self.records: deque[dict[str, Any]] = deque(maxlen=size)
        self.failures = 0

    def _record(self, **item: Any) -> None:
        self.failures += int(not item.get("ok", True))
        self.records.append(item)


class VLMReasoningVerifier(_Recorder):
    """V_c(H_t, c, O_t, I) = P(yes) of a VLM asked the paper's question."""

    def __init__(self, config: VLMReasoningVerifierConfig, backend: VLMBackend) -> None:
        super().__init__()
        self.config = config
        self.backend = backend
        self._examples = [(ex, _load_image(ex.image)) for ex in config.examples]

    def style(self, reasoning: Reasoning) -> str:
        """`spatial` or `textual`: the prompt used for `reasoning` (`auto` picks by its format)."""
        if self.config.prompt != "auto":
            return self.config.prompt
        return "spatial" if reasoning.format in SPATIAL_FORMATS else "textual"

    def sends_history_images(self, reasoning: Reasoning) -> bool:
        """Whether the prompt for `reasoning` shows past observations as images (the textual
        prompt's `history_images` knob; the spatial prompt always does)."""
        return self.style(reasoning) == "spatial" or self.config.history_images

    def _image(self, obs: Observation) -> np.ndarray:
        cam = self.config.camera
        return np.asarray(obs.images[cam] if cam else obs.image)

    def _drawn(self, obs: Observation, reasoning: Reasoning) -> np.ndarray | None:
        if self.config.visual_prompt and has_visual_prompt(reasoning.fields):
            return draw_visual_prompt(self._image(obs), reasoning.fields)
        return None

    def textual(self, obs: Observation, instruction: str, reasoning: Reasoning, history: Sequence[HistoryEntry]) -> Message:
        """The textual/multimodal prompt for one trace."""
        images: list[np.ndarray] = []
        if history and self.config.history_images:
            desc = "**Visual Progression (historical to current observations):**\n"
            for h in history:
                desc += f"Historical observation (step {h.step}): {P.IMAGE}\n"
                images.append(self._image(h.observation))
            desc += f"Current observation (step {obs.step}): {P.IMAGE}"
        else:
            desc = f"**Current Observation:**\n{P.IMAGE}"
        images.append(self._image(obs))
        ctx = history_block(history, self.config.max_reasoning_chars)
        body = self._text(reasoning)
        drawn = self._drawn(obs, reasoning)
        if drawn is not None:
            body = f"Visual prompt (the reasoning drawn on the current observation): {P.IMAGE}\n{body}"
            images.append(drawn)
        text = P.REASONING_VERIFIER_PROMPT.format(
            instruction=instruction, image_description=desc, history_context=ctx, ecot_reasoning_text=body
        )
        return build_user_message(text, images)

    def spatial(self, obs: Observation, instruction: str, reasoning: Reasoning, history: Sequence[HistoryEntry]) -> Message:
        """The spatial prompt for one trace (the trace drawn on the current observation)."""
        images: list[np.ndarray] = []
        examples = ""
        if self._examples:
            examples = P.SPATIAL_EXAMPLES_HEADER
            for k, (ex, img) in enumerate(self._examples, 1):
                examples += P.SPATIAL_EXAMPLE.format(k=k, instruction=ex.instruction, image=P.IMAGE, answer=ex.answer)
                images.append(img)
        drawn = self._drawn(obs, reasoning)
        images.append(self._image(obs) if drawn is None else drawn)
        hist = ""
        if history:
            hist = P.SPATIAL_HISTORY_HEADER
            for h in history:
                hist += P.SPATIAL_HISTORY_ITEM.format(image=P.IMAGE, reasoning=self._text(h.pair.reasoning))
                past = self._drawn(h.observation, h.pair.reasoning)
                images.append(self._image(h.observation) if past is None else past)
        text = P.SPATIAL_VERIFIER_PROMPT.format(
            examples=examples, instruction=instruction, image_observation=P.IMAGE, history=hist
        )
        return build_user_message(text, images)

    def _text(self, reasoning: Reasoning) -> str:
        return P.sanitize(reasoning.text)[: self.config.max_reasoning_chars]

    def prompt(self, obs: Observation, instruction: str, reasoning: Reasoning, history: Sequence[HistoryEntry]) -> Message:
        """The user message asking about `reasoning` (prompt style per `config.prompt`)."""
        build = self.spatial if self.style(reasoning) == "spatial" else self.textual
        return build(obs, instruction, reasoning, history)

    def score(
        self, obs: Observation, instruction: str, reasonings: Sequence[Reasoning], history: Sequence[HistoryEntry]
    ) -> Scores:
        """P(yes) per trace, with an ok flag each: an answer without a yes/no token, or every
        trace of a batch the engine failed on (`on_error: fail`), scores 0 with ok False and a note."""
        if not reasonings:
            return Scores.all_ok(np.zeros(0))
        convs = [[self.prompt(obs, instruction, r, history)] for r in reasonings]
        try:
            answers = self.backend.score_yes_no(convs)
        except BackendError as e:
            if self.config.on_error == "raise":
                raise
            note = f"{type(e).__name__}: {e}"[:200]
            self._record(step=obs.step, ok=False, note=note, p_yes=None)
            return Scores.failed(len(reasonings), note)
        for a in answers:
            self._record(step=obs.step, ok=a.ok, note=a.note, p_yes=a.p_yes, yes=a.yes_mass, no=a.no_mass)
        values = np.clip(np.array([a.p_yes if a.ok else 0.0 for a in answers], dtype=np.float64), 0.0, 1.0)
        return Scores(values, np.array([a.ok for a in answers], dtype=bool),
                      tuple("" if a.ok else (a.note or "no yes/no answer token") for a in answers))


def _load_image(path: str) -> np.ndarray:
    from PIL import Image

    try:
        return np.asarray(Image.open(resolve(path)).convert("RGB"))
    except OSError as e:
        raise ValueError(f"spatial example image {path!r} cannot be read: {e}") from None


class VLMFeedbackAdvisor(_Recorder):
    """F: the paper's feedback prompt, answered by a VLM (raw text; the engine cleans it)."""

    def __init__(self, config: VLMAdvisorConfig, backend: VLMBackend) -> None:
        super().__init__()
        self.config = config
        self.backend = backend
        self._calls = 0

    @property
    def uses_history(self) -> bool:
        """Whether the prompt shows H_t (`config.history`)."""
        return self.config.history

    def sends_history_images(self) -> bool:
        """Whether past observations go to the backend as images."""
        return self.config.history and self.config.history_images

    def prompt(self, rejected: Rejected) -> Message:
        """The feedback request for the rejected best pair: f(H_t, J*, O_t, I) of Algorithm 1.

        With `config.history`, the history block of the verifier's prompt (the executed pairs of
        H_t) follows the objective, and with `history_images` their observations precede the
        current one, oldest first.
        """
        obs, instruction, pair, score, action_score = (
            rejected.obs, rejected.instruction, rejected.pair, rejected.score, rejected.action_score)
        reward = action_score is not None and np.isfinite(action_score)
        history = list(rejected.history) if self.config.history else []
        text = P.FEEDBACK_PROMPT.format(
            reward_question=P.FEEDBACK_REWARD_QUESTION if reward else "",
            instruction=instruction,
            reasoning_text=P.sanitize(pair.reasoning.text)[: self.config.max_reasoning_chars],
            score=float(score),
            reward_section=(
                P.FEEDBACK_REWARD_SECTION.format(action_score=float(action_score), action=format_action(pair.action))  # type: ignore[arg-type]
                if reward
                else ""
            ),
        ).rstrip()
        if history:
            text = text.replace(P.FEEDBACK_OBJECTIVE_END.format(instruction=instruction),
                                P.FEEDBACK_OBJECTIVE_END.format(instruction=instruction)
                                + history_block(history, self.config.max_reasoning_chars), 1)
        image = np.asarray(obs.image)
        if self.config.visual_prompt and has_visual_prompt(pair.reasoning.fields):
            image = draw_visual_prompt(image, pair.reasoning.fields)
        past = [np.asarray(h.observation.image) for h in history] if self.sends_history_images() else []
        return Message("user", (*past, image, text))

    def feedback(self, rejected: Rejected) -> str:
        """Raw generated feedback ("" on an engine failure when `on_error: fail`)."""
        obs = rejected.obs
        conv = [self.prompt(rejected)]
        seed = self.config.seed + self._calls
        self._calls += 1
        try:
            raw = self.backend.generate([conv], self.config.max_new_tokens, self.config.temperature, seed)[0]
        except BackendError as e:
            if self.config.on_error == "raise":
                raise
            self._record(step=obs.step, ok=False, raw="", note=f"{type(e).__name__}: {e}")
            return ""
        usable = clean_feedback(raw) is not None
        self._record(step=obs.step, ok=usable, raw=raw, note="" if usable else "empty or garbage feedback")
        return raw


@REASONING_VERIFIERS.register("vlm")
@dataclass
class VLMReasoningVerifierConfig(ReasoningVerifierConfig):
    """Zero-shot VLM reasoning verifier (Qwen2.5-VL-7B in the paper).

    Attributes:
        backend: the engine, `{type: transformers|vllm|openai, ...}`.
        prompt: `auto` picks the spatial prompt for MolmoAct traces, the textual one otherwise.
        history: null (default): the strategy's window K, every entry it passes. A number must
            equal the strategy's K (`strategy.history`); a different one is a config error, so
            that one place sets K.
        history_images: include the historical observations as images (the textual prompt;
            the spatial prompt always shows them, the history being images with traces drawn).
        visual_prompt: draw the trace's boxes/points on the observation.
        camera: which `Observation.images` entry to show (empty: the primary camera).
        examples: few-shot examples of the spatial prompt (default: the three shipped ones,
            rendered from LIBERO-Object scenes; `[]` omits the block).
        max_reasoning_chars: traces are cut to this length.
        on_error: `raise` engine errors (server down...) or score the batch 0 and record it.
    """

    backend: VLMBackendConfig = field(default_factory=TransformersBackendConfig)
    prompt: Literal["auto", "textual", "spatial"] = "auto"
    history: int | None = knob(None, ge=0, doc="K, when set: must equal strategy.history")
    history_images: bool = True
    visual_prompt: bool = True
    camera: str = ""
    examples: list[SpatialExample] = field(default_factory=shipped_examples)
    max_reasoning_chars: int = knob(4000, ge=1)
    on_error: Literal["raise", "fail"] = "raise"

    def build(self, **context: Any) -> VLMReasoningVerifier:
        return VLMReasoningVerifier(self, self.backend.build())


@ADVISORS.register("vlm")
@dataclass
class VLMAdvisorConfig(AdvisorConfig):
    """VLM feedback advisor (the reasoning verifier's model in the paper).

    Attributes:
        backend: the engine, `{type: transformers|vllm|openai, ...}`.
        max_new_tokens: generation budget (the engine keeps 2-3 sentences).
        temperature: 0 for greedy decoding.
        seed: base seed of sampled feedback (incremented per call).
        visual_prompt: draw the rejected trace's boxes/points on the observation.
        history: put the history block (H_t's executed pairs, as in the verifier's prompt) into
            the feedback prompt (Algorithm 1's f(H_t, J*, O_t, I)).
        history_images: also send H_t's observations as images, before the current one.
        max_reasoning_chars: traces are cut to this length.
        on_error: `raise` engine errors or return "" (no feedback) and record it.
    """

    backend: VLMBackendConfig = field(default_factory=TransformersBackendConfig)
    max_new_tokens: int = knob(96, ge=1)
    temperature: float = knob(0.0, ge=0)
    seed: int = 0
    visual_prompt: bool = True
    history: bool = True
    history_images: bool = True
    max_reasoning_chars: int = knob(4000, ge=1)
    on_error: Literal["raise", "fail"] = "raise"

    def build(self, **context: Any) -> VLMFeedbackAdvisor:
        return VLMFeedbackAdvisor(self, self.backend.build())

    def reads_history(self) -> bool:
        return self.history
