"""Exact number text: what spec strings, patched XML and provenance write."""

from __future__ import annotations


def format_number(x: float) -> str:
    """Shortest exact decimal form, so that ``float(format_number(x)) == x``."""
    text = repr(float(x))
    return text[:-2] if text.endswith(".0") else text
