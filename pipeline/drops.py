"""Why a leg cycle was not used: the reasons, their cumulative counts and the warnings.

Every unusable cycle is counted by reason; a reason that is bad input (a NaN, a gap, a
missing classifier...) also becomes a ``PipelineWarning`` carrying that count, while a
reason that is part of normal operation (``QUIET_REASONS``: a cycle cut short by a gait
change) is only counted.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence

from pipeline.events import PipelineWarning

# Drop reasons that are part of normal operation, not bad input: no warning event.
QUIET_REASONS: frozenset[str] = frozenset({"gait_change"})
WARNING_TEXT: dict[str, str] = {
    "non_finite": "a sample was NaN or Inf",
    "missing_sensor": "a frame lacked a sensor or had the wrong shape",
    "time_backwards": "timestamps went backwards",
    "gap": "a gap of more than 0.2 s between frames",
    "too_few_samples": "the cycle had too few samples",
    "stalled": "the reference leg stopped turning",
    "no_classifier": "no classifier was trained for this gait",
    "classifier_error": "the classifier failed on the packet",
    "internal_error": "the pipeline failed on this input",
}


class DropLog:
    """Cumulative count of unusable cycles by reason (plain data, so it deep-copies)."""

    def __init__(self) -> None:
        self.counts: dict[str, int] = {}

    def count(self, reason: str, n: int = 1) -> int:
        """Add ``n`` drops for ``reason`` without a warning; the new total."""
        total = self.counts.get(reason, 0) + n
        self.counts[reason] = total
        return total

    def warn(self, t_ns: int, code: str, detail: str = "") -> PipelineWarning:
        """Count one drop for ``code`` and the warning that reports it (with the total)."""
        text = WARNING_TEXT.get(code, code)
        return PipelineWarning(
            t_ns=t_ns,
            code=code,
            message=f"packet dropped: {text}" + (f" ({detail})" if detail else ""),
            count=self.count(code),
        )

    def drop(self, t_ns: int, reason: str, detail: str = "") -> PipelineWarning | None:
        """Count one drop; its warning, or None for a ``QUIET_REASONS`` reason."""
        if reason in QUIET_REASONS:
            self.count(reason)
            return None
        return self.warn(t_ns, reason, detail)


def run_notes(counts: Mapping[str, int], *, classified: int, packets: str,
              walked: Sequence[str], trained: Collection[str] | None) -> list[str]:
    """Notes for a run's summary when the pipeline could not say much about it.

    ``counts``: pipeline warnings by code; ``classified``: packets classified; ``packets``:
    the model's packet kind; ``walked``: the gaits walked; ``trained``: the gaits the model
    has classifiers for (None: it does not say). Packets of a gait without a classifier are
    dropped (``no_classifier``), and frames that never make a packet (a leg-cycle model on a
    log whose reference leg never turns) give no warning at all: both would leave a summary
    with few or no terrain estimates and no word why.
    """
    notes: list[str] = []
    missing = [g for g in dict.fromkeys(walked) if trained is not None and g not in trained]
    if counts.get("no_classifier"):
        notes.append(f"the model has no classifier for gait {', '.join(missing) or '?'} "
                     f"(it has {', '.join(sorted(trained or [])) or 'none'}): "
                     f"{counts['no_classifier']} packet(s) of it were dropped unclassified; "
                     "train the model on logs of that gait")
    if classified == 0 and not any(counts.values()):
        notes.append("no leg cycle was found: the reference leg never completed a cycle (a "
                     "log without leg angles, e.g. IMU-only, needs a model trained with "
                     "--packets window)" if packets == "cycle" else
                     "no time window was complete (the run is shorter than one window)")
    return notes
