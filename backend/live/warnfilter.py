"""Which pipeline warnings reach the operator: a warning is news, not a metronome.

The engine warns for every leg cycle it drops (``pipeline/drops.py``). Two of those are not
news to a person at the console (issue 12, bug 8):

- the cycle cut by a HALT: the legs stood still on purpose, so the packet that spans the halt
  ends "stalled" after the resume. Not a sensor fault: from a halt until the first usable
  packet after the resume, ``stalled`` drops are counted (``halt_cut``), not warned;
- a gait without a classifier drops every cycle, one warning a second: it is said once per
  gait, and again only after the robot walked another gait in between.

Everything else passes unchanged. Runs on the runtime loop only (no lock of its own).
"""

from __future__ import annotations

import dataclasses

from pipeline.events import PacketClassified, PipelineEvent, PipelineWarning


class WarningFilter:
    """Decides, per pipeline event, whether a warning is emitted (see the module doc)."""

    def __init__(self) -> None:
        self.reset()

    def reset(self) -> None:
        self._halt_cut = False
        self._no_classifier: str | None = None  # the gait already warned about
        self.halt_cut = 0  # stalled drops not warned because a halt cut the cycle
        self.repeats = 0  # no-classifier warnings not repeated

    def halted(self) -> None:
        """The legs were stopped on purpose (HALT, a safe halt)."""
        self._halt_cut = True

    def walked(self, gait: str) -> None:
        """The gait of this frame: another gait re-arms the no-classifier warning."""
        if self._no_classifier is not None and gait != self._no_classifier:
            self._no_classifier = None

    def admit(self, event: PipelineEvent, *, gait: str, halted: bool) -> PipelineEvent | None:
        """``event`` as it should be emitted, or None to keep it quiet."""
        if isinstance(event, PacketClassified):
            if event.usable and not halted:
                self._halt_cut = False
            return event
        if not isinstance(event, PipelineWarning):
            return event
        if event.code == "stalled" and (self._halt_cut or halted):
            self.halt_cut += 1
            return None
        if event.code == "no_classifier":
            if self._no_classifier == gait:
                self.repeats += 1
                return None
            self._no_classifier = gait
            return dataclasses.replace(event, message=(
                f"{event.message}; every cycle of gait {gait} is dropped (said once: again "
                "only after another gait was walked)"))
        return event
