"""Request-body text that is refused when it cannot be kept: ``CleanStr``.

Everything a client sends ends up in an audit record (the recording, /ws, the log), and a
lone surrogate (``"\\ud800"`` in JSON, or the raw bytes ``ED A0 80``) or a control character
cannot be written there. ``backend.core.text.safe`` makes such text harmless where a command
must never fail (halt); everywhere else the request is refused with a 422 that names the
character and says what is accepted, instead of being silently altered.
"""

from __future__ import annotations

from typing import Annotated

from pydantic import AfterValidator

from backend.core.text import first_unsafe

ACCEPTED = "printable Unicode text (tab and newline allowed)"


def _clean(text: str) -> str:
    bad = first_unsafe(text)
    if bad is not None:
        i, char = bad
        kind = "a lone surrogate" if "\ud800" <= char <= "\udfff" else "a control character"
        raise ValueError(f"text has {kind} (U+{ord(char):04X}) at position {i}; "
                         f"accepted: {ACCEPTED}")
    return text


CleanStr = Annotated[str, AfterValidator(_clean)]
"""A ``str`` field that refuses surrogates and control characters (422 via pydantic)."""
