"""One interface for VLM engines: yes/no scoring as P(yes), and text generation.

A conversation is a sequence of `Message`s whose content interleaves text and images (HxWx3
uint8 RGB arrays). Every engine answers two calls, batched over conversations:

* `score_yes_no(convs)`: the next-token distribution after the assistant prompt, reduced to
  P(yes) = m_yes / (m_yes + m_no), where m_yes is the probability mass of the answer tokens
  "yes"/"Yes" and m_no that of "no"/"No". When neither appears (an engine that only reports
  top-k log-probabilities), the answer is a recorded failure with P(yes) = 0.
* `generate(convs, ...)`: sampled or greedy text.

Nothing here imports torch; engines import their heavy dependencies when built.
"""

from __future__ import annotations

import base64
import io
import math
from abc import ABC, abstractmethod
from collections.abc import Iterable, Sequence
from dataclasses import dataclass
from typing import Any, Literal

import numpy as np

YES_TOKENS: tuple[str, ...] = ("yes", "Yes")
NO_TOKENS: tuple[str, ...] = ("no", "No")


class BackendError(RuntimeError):
    """An engine could not answer (server down, malformed response, model failure)."""


class BackendUnavailable(BackendError, ImportError):
    """The engine's optional dependency is missing; the message names the extra to install."""


class ImageTypeError(TypeError):
    """An image part is not an HxWx3 uint8 array (or a PIL image)."""


@dataclass(frozen=True)
class Message:
    """One chat turn.

    Attributes:
        role: `system`, `user` or `assistant`.
        content: text pieces and images (HxWx3 uint8 RGB), in order.
    """

    role: Literal["system", "user", "assistant"]
    content: tuple[str | np.ndarray, ...]


Conversation = Sequence[Message]


@dataclass(frozen=True)
class YesNo:
    """A yes/no answer reduced to P(yes).

    Attributes:
        p_yes: m_yes / (m_yes + m_no); 0.0 when `ok` is False.
        yes_mass: probability mass of the "yes" tokens.
        no_mass: probability mass of the "no" tokens.
        ok: False when neither answer token was seen (scored as a failure).
        note: why `ok` is False, for diagnostics.
    """

    p_yes: float
    yes_mass: float
    no_mass: float
    ok: bool = True
    note: str = ""


def as_image(image: Any, where: str = "image") -> np.ndarray:
    """Validates an image part: an HxWx3 uint8 array, or a PIL image (converted to RGB).

    Raises:
        ImageTypeError: naming `where`, the type and shape received.
    """
    if hasattr(image, "convert") and hasattr(image, "size") and not isinstance(image, np.ndarray):
        image = np.asarray(image.convert("RGB"))
    if not isinstance(image, np.ndarray):
        raise ImageTypeError(f"{where} must be an HxWx3 uint8 numpy array or a PIL image, got {type(image).__name__}")
    if image.dtype != np.uint8 or image.ndim != 3 or image.shape[2] != 3 or min(image.shape[:2]) < 1:
        raise ImageTypeError(
            f"{where} must be an HxWx3 uint8 RGB array, got dtype {image.dtype} shape {tuple(image.shape)}"
        )
    return image


def check_conversation(conv: Conversation) -> tuple[Message, ...]:
    """Validates roles and parts; returns the messages with images as validated arrays."""
    if isinstance(conv, Message) or not isinstance(conv, Sequence) or not conv:
        raise TypeError(f"a conversation must be a non-empty sequence of Message, got {type(conv).__name__}")
    out = []
    for i, msg in enumerate(conv):
        if not isinstance(msg, Message):
            raise TypeError(f"message {i} must be a Message, got {type(msg).__name__}")
        if msg.role not in ("system", "user", "assistant"):
            raise ValueError(f"message {i} has unknown role {msg.role!r}")
        parts: list[str | np.ndarray] = []
        for j, part in enumerate(msg.content):
            parts.append(part if isinstance(part, str) else as_image(part, f"message {i} part {j}"))
        out.append(Message(msg.role, tuple(parts)))
    return tuple(out)


def user(*parts: str | np.ndarray) -> Message:
    """A user message from text and image parts."""
    return Message("user", tuple(parts))


def yes_no_from_masses(yes_mass: float, no_mass: float) -> YesNo:
    """P(yes) from the two masses; a zero total is a recorded failure."""
    total = yes_mass + no_mass
    if not math.isfinite(total) or total <= 0.0:
        return YesNo(0.0, float(yes_mass), float(no_mass), ok=False, note="no yes/no answer token")
    return YesNo(float(yes_mass / total), float(yes_mass), float(no_mass))


def yes_no_from_top_logprobs(
    top: Iterable[tuple[str, float]], yes: Sequence[str] = YES_TOKENS, no: Sequence[str] = NO_TOKENS
) -> YesNo:
    """P(yes) from (token text, log-probability) pairs of the first generated token.

    Token texts are compared after stripping whitespace (" yes" counts as "yes"); several
    tokens with the same text add up.
    """
    y = n = 0.0
    for text, logprob in top:
        if logprob is None or not math.isfinite(float(logprob)):
            continue
        word = str(text).strip()
        if word in yes:
            y += math.exp(float(logprob))
        elif word in no:
            n += math.exp(float(logprob))
    result = yes_no_from_masses(y, n)
    if not result.ok:
        return YesNo(0.0, 0.0, 0.0, ok=False, note="neither yes nor no among the top log-probabilities")
    return result


def image_to_data_url(image: np.ndarray) -> str:
    """PNG data URL of an RGB image (for OpenAI-style `image_url` parts)."""
    from PIL import Image

    buf = io.BytesIO()
    Image.fromarray(as_image(image)).save(buf, format="PNG")
    return "data:image/png;base64," + base64.b64encode(buf.getvalue()).decode("ascii")


def data_url_to_image(url: str) -> np.ndarray:
    """Decodes a base64 `data:image/...` URL to an RGB array.

    Raises:
        ImageTypeError: for other URL schemes or undecodable data.
    """
    from PIL import Image

    if not isinstance(url, str) or not url.startswith("data:image/") or ";base64," not in url:
        raise ImageTypeError("image_url must be a base64 data:image/... URL (remote URLs are not fetched)")
    try:
        raw = base64.b64decode(url.split(";base64,", 1)[1], validate=True)
        return np.asarray(Image.open(io.BytesIO(raw)).convert("RGB"))
    except Exception as e:
        raise ImageTypeError(f"image_url does not decode to an image: {e}") from None


def to_openai_messages(conv: Conversation) -> list[dict[str, Any]]:
    """Converts a conversation to OpenAI chat-completions `messages` (images as data URLs)."""
    out = []
    for msg in check_conversation(conv):
        content: list[dict[str, Any]] = []
        for part in msg.content:
            if isinstance(part, str):
                content.append({"type": "text", "text": part})
            else:
                content.append({"type": "image_url", "image_url": {"url": image_to_data_url(part)}})
        out.append({"role": msg.role, "content": content})
    return out


class VLMBackend(ABC):
    """Base of the engines (`transformers`, `vllm`, `openai`)."""

    name: str = "vlm"

    @abstractmethod
    def score_yes_no(self, convs: Sequence[Conversation]) -> list[YesNo]:
        """One yes/no answer per conversation (the assistant prompt is added by the engine)."""

    def p_yes(self, convs: Sequence[Conversation]) -> np.ndarray:
        """P(yes) per conversation, shape (len(convs),), in [0, 1]."""
        return np.array([r.p_yes for r in self.score_yes_no(convs)], dtype=np.float64)

    @abstractmethod
    def generate(
        self, convs: Sequence[Conversation], max_new_tokens: int = 64, temperature: float = 0.0, seed: int = 0
    ) -> list[str]:
        """Generated text per conversation (greedy when `temperature` is 0)."""

    def close(self) -> None:  # noqa: B027 - optional hook, a no-op by default
        """Releases engine resources (connections, GPU memory)."""
