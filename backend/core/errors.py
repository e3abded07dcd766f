"""The errors every layer may raise, and the domain's refusals.

``GaitwiseError`` and its subclasses are bad input or a bad state the user can fix: the
command line prints them as ``gaitwise: error: ...`` (exit 2) and the server answers them
with a 4xx, never a traceback. Messages name the thing, the problem and what would be
accepted.

``Refused`` is the domain saying no to an operator command (a held lease, a halted robot, a
command that needs confirmation). It carries a stable ``code``; ``backend.api`` maps codes to
HTTP statuses (``HTTP_STATUS``), so nothing below the API knows about HTTP.
"""

from __future__ import annotations

from typing import Any


class GaitwiseError(Exception):
    """Bad input or state that the user can fix; the message says how."""


class SourceError(GaitwiseError):
    """A source cannot deliver: bad file, bad parameters. The message says what to do."""


class ModelFileError(GaitwiseError, ValueError):
    """A model file cannot be used (missing, corrupt, another version, hash mismatch)."""


# Refusal codes and the HTTP status the API answers each with.
HTTP_STATUS: dict[str, int] = {
    "unauthenticated": 401,   # no or wrong operator token
    "cross_origin": 403,      # sent by a web page that is not the console (backend/api/guards.py)
    "invalid": 422,           # a value out of range, an unknown gait or mode
    "no_lease": 409,          # nobody holds the control lease
    "lease_held": 409,        # another operator holds it
    "needs_confirmation": 409,
    "halted": 409,            # the robot is halted: resume first
    "not_halted": 409,        # resume while not halted
    "not_armed": 409,         # disarm with nothing armed
    "busy": 409,              # already recording, a training job running
    "cannot_record": 409,     # the recordings folder cannot be written
    "not_recording": 409,
    "no_replay": 409,         # replay controls with no replay loaded
    "not_available": 409,     # the source cannot do it (seek a live run)
    "not_found": 404,
    "link_lost": 409,         # the live robot link is down: only HALT is accepted
}


class Refused(Exception):
    """The domain refuses a command: a stable ``code``, a message that says what to do.

    ``extra`` carries fields a client may act on (``holder``, ``valid``, ``field``,
    ``needs_confirmation``).
    """

    def __init__(self, code: str, message: str, **extra: Any) -> None:
        if code not in HTTP_STATUS:
            raise ValueError(f"unknown refusal code {code!r}")
        super().__init__(message)
        self.code = code
        self.message = message
        self.extra = extra

    @property
    def status(self) -> int:
        """The HTTP status ``backend.api`` answers this refusal with."""
        return HTTP_STATUS[self.code]
