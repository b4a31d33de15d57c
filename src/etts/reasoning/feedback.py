"""The feedback advisor's output, cleaned before it reaches the next prompt.

The strategy (`engine.strategies`) and the VLM advisor (`verifiers.vlm`, which records whether
its output was usable) both apply it, so it lives below both.
"""

from __future__ import annotations

import re

_SENTENCE = re.compile(r"(?<=[.!?])\s+")


def clean_feedback(raw: str | None, max_sentences: int = 3, min_letters: int = 8) -> str | None:
    """Trims generated feedback to `max_sentences`; empty or garbage output becomes None.

    Garbage: fewer than `min_letters` letters, or mostly non-letter characters (repeated
    tokens, bytes, JSON fragments from a confused model).
    """
    if not raw:
        return None
    text = " ".join(raw.replace("\x00", " ").split())
    letters = sum(ch.isalpha() for ch in text)
    if letters < min_letters or letters < 0.5 * len(text.replace(" ", "")):
        return None
    sentences = [s for s in _SENTENCE.split(text) if s]
    return " ".join(sentences[:max_sentences]).strip() or None
