"""Text from clients made safe to keep: every record must encode as UTF-8 JSON.

A JSON body may carry a lone surrogate (``"\\ud800"``) or raw surrogate bytes; Python keeps
them as ``str``, but they cannot be encoded as UTF-8, so one such record would fail every
sink that writes it. ``safe`` replaces them (and other control characters but tab and
newline) with U+FFFD and bounds the length; ``is_clean`` tells a validator to refuse them.
"""

from __future__ import annotations

import re
from typing import Any

_UNSAFE = re.compile(r"[\ud800-\udfff\x00-\x08\x0b\x0c\x0e-\x1f\x7f]")
REPLACEMENT = "\ufffd"


def is_clean(text: str) -> bool:
    """True if ``text`` has no surrogates or control characters (tab and newline are fine)."""
    return _UNSAFE.search(text) is None


def first_unsafe(text: str) -> tuple[int, str] | None:
    """(position, character) of the first character ``is_clean`` refuses, or None."""
    m = _UNSAFE.search(text)
    return None if m is None else (m.start(), m.group())


def safe(text: Any, max_len: int = 500) -> str:
    """``text`` as a string that encodes as UTF-8, at most ``max_len`` characters."""
    if not isinstance(text, str):
        text = str(text)
    return _UNSAFE.sub(REPLACEMENT, text[:max_len])


def safe_args(value: Any, *, depth: int = 0) -> Any:
    """A JSON-like value (dict, list, str, number) with every string made ``safe``.

    Keys too; nesting deeper than 5 levels and containers over 50 items are cut, so an
    audited argument stays small whatever a client sent.
    """
    if isinstance(value, str):
        return safe(value)
    if isinstance(value, bool | int | float) or value is None:
        return value
    if depth >= 5:
        return safe(repr(value), 200)
    if isinstance(value, dict):
        return {safe(k, 100): safe_args(v, depth=depth + 1)
                for k, v in list(value.items())[:50]}
    if isinstance(value, list | tuple):
        return [safe_args(v, depth=depth + 1) for v in list(value)[:50]]
    return safe(repr(value), 200)
