"""Notes for a headless run's summary (``gaitwise simulate``, ``gaitwise replay``) when the
pipeline could not say much about it, and why.

Packets of a gait without a classifier are dropped (``no_classifier``), and frames that
never make a packet give no warning at all (a leg-cycle model on a log whose reference leg
never turns, a run shorter than one cycle or window): each would leave a summary with few or
no terrain estimates and no word why. The advice names CLI flags, so it lives here, not in
the pipeline.
"""

from __future__ import annotations

from collections.abc import Collection, Mapping, Sequence

from backend.recording.frame_check import HALT


def run_notes(counts: Mapping[str, int], *, packets_seen: int, packets: str,
              walked: Sequence[str], trained: Collection[str] | None,
              leg_turned: bool | None = None) -> list[str]:
    """The notes: ``counts``, pipeline warnings by code; ``packets_seen``, packets the
    pipeline was given (classified or dropped); ``packets``, the model's packet kind;
    ``walked``, the gaits walked; ``trained``, the gaits the model has classifiers for
    (None: it does not say); ``leg_turned``, whether the reference leg's angle changed at
    all (None: not known)."""
    notes: list[str] = []
    if counts:
        notes.append("the pipeline dropped packets: " + ", ".join(
            f"{n} {code}" for code, n in counts.items()))
    dropped = counts.get("no_classifier")
    if dropped:
        # (a halted robot makes no packets: "halt" is never a gait that needs a classifier)
        missing = [] if trained is None else [g for g in dict.fromkeys(walked)
                                              if g not in trained and g != HALT]
        which = (f"gait{'s' if len(missing) > 1 else ''} {', '.join(missing)}" if missing
                 else "a walked gait")
        has = "" if trained is None else f" (it has {', '.join(sorted(trained)) or 'none'})"
        notes.append(f"the model has no classifier for {which}{has}: {dropped} packet(s) "
                     f"were dropped unclassified; train the model on logs of "
                     f"{'those gaits' if len(missing) > 1 else 'that gait'}")
    if packets_seen == 0 and not any(counts.values()):
        if packets != "cycle":
            notes.append("no time window was complete (the run is shorter than one window)")
        elif leg_turned is False:
            notes.append("no leg cycle was found: the reference leg's angle never changed (a "
                         "log without leg angles, e.g. IMU-only, needs a model trained with "
                         "--packets window)")
        else:
            notes.append("no leg cycle was completed (the run is shorter than one leg "
                         "cycle, or the robot was halted)")
    return notes
