"""Reasoning text: the formats of the supported VLA families (see `etts.reasoning.base`), the
paper's verifier and advisor prompts (`prompts`) and advisor feedback cleaning (`feedback`)."""

from etts.reasoning.base import FORMATS, ReasoningFormat, format_names, get_format

__all__ = ["FORMATS", "ReasoningFormat", "format_names", "get_format"]
