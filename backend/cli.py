"""The ``gaitwise`` command line: one entry point, a subcommand per job.

Each subcommand lives in ``backend/commands/<name>.py`` and exposes
``register(subparsers) -> None``, which adds its parser and sets ``func(args) -> int``.
Bad input (ValueError, ``GaitwiseError``, an OSError such as a missing file) prints
``gaitwise: error: ...`` and exits 2, never a traceback.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from collections.abc import Sequence

from backend.core.errors import GaitwiseError

# Order is the order --help lists them in.
COMMANDS: tuple[str, ...] = (
    "serve", "simulate", "calibrate", "train", "replay", "experiments", "report",
    "recordings", "recover", "import_ros2", "import_csv", "robot_sim",
)


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog="gaitwise",
        description="Field console and tools for an adaptive amphibious hexapod (Aqua / RHex): "
        "terrain identification from proprioception and gait adaptation.",
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMANDS:
        try:
            module = importlib.import_module(f"backend.commands.{name}")
        except ModuleNotFoundError as exc:
            if exc.name != f"backend.commands.{name}":
                raise
            continue  # not built yet
        module.register(sub)
    return parser


# Options whose value may begin with "-" (a label's start: "-5:20=sand"), by command.
# argparse reads "--label -5:20=sand" as two options and says only "expected one argument";
# joined as "--label=-5:20=sand", the label's own check says what is wrong with it. (A value
# holding ":" is never an option name.) Only in that command, and never after "--".
_DASH_VALUED = {"train": ("--label",)}


def _join_dash_values(argv: Sequence[str]) -> list[str]:
    command = next((tok for tok in argv if not tok.startswith("-")), None)
    options = _DASH_VALUED.get(command or "", ())
    out: list[str] = []
    it = iter(argv)
    for tok in it:
        if tok == "--":
            return [*out, tok, *it]
        if tok in options:
            value = next(it, None)
            if value is not None and value.startswith("-") and ":" in value:
                out.append(f"{tok}={value}")
                continue
            out.append(tok)
            if value is not None:
                out.append(value)
            continue
        out.append(tok)
    return out


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(_join_dash_values(sys.argv[1:] if argv is None else argv))
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    try:
        return int(args.func(args) or 0)
    # OSError, not just FileNotFoundError & co.: an output path under a file
    # (NotADirectoryError), a full or read-only disk are bad input too, never a traceback.
    except (ValueError, GaitwiseError, OSError) as exc:
        print(f"gaitwise: error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
