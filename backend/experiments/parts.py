"""The experiment parts by name, and what each runs: plain data, no imports.

``gaitwise experiments --only`` lists them in its help and checks its argument against them,
and ``suite`` runs them, so the help, the error and what runs never disagree. Kept apart from
the experiments themselves so the command's ``--help`` loads none of them.
"""

from __future__ import annotations

PARTS: tuple[str, ...] = ("semisynthetic", "classification", "robot_data", "courses",
                          "unknown")
REPORT_PARTS: tuple[str, ...] = ("simulator",) + PARTS
# Run only when asked (--only real): it needs ../shared/data/dogsurf (never downloaded).
OPTIONAL_PARTS: tuple[str, ...] = ("real",)
# What an optional part needs, for the help.
OPTIONAL_HELP: dict[str, str] = {
    "real": "DogSurf switching sequences on real Go1 IMU logs, 5 seeds from --seed; needs "
            "../shared/data/dogsurf beside the checkout or GAITWISE_SHARED; never downloaded",
}
