"""Reasoning formats of the supported VLA families (see `etts.reasoning.base`)."""

from etts.reasoning.base import FORMATS, ReasoningFormat, format_names, get_format

__all__ = ["FORMATS", "ReasoningFormat", "format_names", "get_format"]
