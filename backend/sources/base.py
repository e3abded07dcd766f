"""The SensorSource protocol and the capabilities a source may declare.

A source is a context manager that yields ``Sample``s (``backend.core.samples``) in time
order and accepts gait commands while it runs. What else it can do is declared by the
protocols it implements, checked with ``isinstance`` (never by probing attribute names):

- ``Haltable``: a robot (or the simulator) that can stop its legs and start again;
- ``Pausable``: playback that can pause (a paused replay is not a stall);
- ``Seekable``: playback with a position, a speed and a seek (replays);
- ``Describable``: metadata of the run it plays (course, seed, model hash...);
- ``Linked``: a live link to a robot (up or lost, ack, clock; ``backend.sources.robot``).
"""

from __future__ import annotations

from collections.abc import Iterator
from typing import Any, Protocol, runtime_checkable

from backend.core.errors import SourceError
from backend.core.samples import Sample
from backend.core.schemas import LinkMsg
from pipeline.gaits import Gait

__all__ = ["Describable", "Haltable", "Linked", "Pausable", "Seekable", "SensorSource",
           "SourceError"]


class _Capability(type(Protocol)):  # type: ignore[misc]
    """``isinstance`` against a capability, answered once per class.

    The typing module's check (Python 3.11) walks the names of every base class on every
    call, 10-30 us, and the runtime asks several times a frame: py-spy found it a third of
    the runtime thread's time holding the GIL, which the event loop answering /ws and
    ``/api/v1/health`` then waits for (issue 9 section 2). A capability is what a class
    declares (methods, properties, attributes its ``__init__`` sets), so the answer for
    one instance is the answer for its class.
    """

    def __instancecheck__(cls, instance: object) -> bool:
        key = (cls, type(instance))
        known = _KNOWN.get(key)
        if known is None:
            known = _KNOWN[key] = super().__instancecheck__(instance)
        return known


# (capability, class) -> isinstance. Not an attribute of _Capability: typing counts the
# metaclass's annotations among a protocol's members.
_KNOWN: dict[tuple[type, type], bool] = {}


@runtime_checkable
class SensorSource(Protocol, metaclass=_Capability):
    """Iterates ``Sample``s in time order; ``command_gait`` applies from the next frame on."""

    def __enter__(self) -> SensorSource: ...

    def __exit__(self, *exc: object) -> None: ...

    def __iter__(self) -> Iterator[Sample]: ...

    def command_gait(self, gait: Gait) -> None: ...

    @property
    def gait(self) -> Gait: ...


@runtime_checkable
class Haltable(Protocol, metaclass=_Capability):
    """Stops the legs (``halt``) until ``resume``; frames keep coming while halted."""

    def halt(self) -> None: ...

    def resume(self) -> None: ...


@runtime_checkable
class Pausable(Protocol, metaclass=_Capability):
    """Playback that can pause: no frames while ``paused``, which is not a sensor stall."""

    @property
    def paused(self) -> bool: ...

    def pause(self) -> None: ...

    def resume(self) -> None: ...


@runtime_checkable
class Seekable(Protocol, metaclass=_Capability):
    """A recorded run with a position: seek, and what the console shows of the playback.

    ``seek_count`` counts seeks asked for; ``delivered_seek_count`` is the seek count of the
    latest sample delivered, so a reader can drop samples read before a seek.
    ``track`` is the recorded sensor track (``backend.recording.reader.SensorTrack``) that
    the runtime re-runs the pipeline over after a seek.
    """

    @property
    def seek_count(self) -> int: ...

    @property
    def delivered_seek_count(self) -> int: ...

    @property
    def track(self) -> Any: ...

    def seek(self, t_ns: int) -> int: ...

    def info(self) -> dict[str, Any]: ...


@runtime_checkable
class Describable(Protocol, metaclass=_Capability):
    """A source that knows about the run it plays (a recording's metadata)."""

    @property
    def metadata(self) -> dict[str, Any]: ...


@runtime_checkable
class Linked(Protocol, metaclass=_Capability):
    """A source on a link to a robot: whether it is up, what the console shows of it,
    warnings (malformed messages...) for the event log, and the fate of each command sent
    (acknowledged, with latency, or not), each handed out once."""

    @property
    def link_up(self) -> bool: ...

    def link_info(self) -> LinkMsg: ...

    def take_warnings(self) -> list[str]: ...

    @property
    def command_seq(self) -> int: ...  # the latest command's sequence number (0: none)

    def label_command(self, seq: int, command: str, command_id: str) -> None: ...

    def take_acks(self) -> list[Any]: ...  # backend.sources.robot.Ack, each handed out once

    def take_raw(self) -> list[Any]: ...  # backend.sources.robot.RawMessage, for the recording
