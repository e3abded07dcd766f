"""Why a leg cycle was not used: the reasons, their cumulative counts and the warnings.

Every unusable cycle is counted by reason; a reason that is bad input (a NaN, a gap, a
missing classifier...) also becomes a ``PipelineWarning`` carrying that count, while a
reason that is part of normal operation (``QUIET_REASONS``: a cycle cut short by a gait
change) is only counted.
"""

from __future__ import annotations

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
