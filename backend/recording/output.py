"""New output files that never replace anything: not an existing file, never an input.

``recover`` and ``import-ros2`` run in the worst moments (after a crash, on the only copy of a
field run), where a swapped IN and OUT or a re-run into the same OUT would destroy data. So
an output must not exist yet (delete it first to redo a run: an explicit step), must not be
one of the inputs by any path (relative, symlink, hard link), and is written to a temporary
file in its own folder, then linked into place only when complete: a failure leaves no
half-written OUT, and a file that appeared meanwhile is still not replaced.

``import-ros2 --force`` (its OUT is derived from a bag that stays untouched) may replace an
existing OUT, atomically and only with a whole file; never an input. ``recover`` has no
``--force``: its OUT is often the only readable copy of a run.
"""

from __future__ import annotations

import contextlib
import os
import tempfile
from collections.abc import Iterator
from pathlib import Path

from backend.recording.errors import OutputExistsError


def _same(a: Path, b: Path) -> bool:
    if a.resolve() == b.resolve():
        return True
    try:
        return os.path.samefile(a, b)
    except OSError:  # one of them does not exist (yet)
        return False


def check_new_output(out: Path | str, *inputs: Path | str, command: str,
                     replace: bool = False) -> Path:
    """``out`` as a Path; OutputExistsError if it is an input or exists already.

    ``command`` names the caller in the messages ("recover", "import-ros2"). ``replace``
    (a command's ``--force``) allows an existing file, never an input nor a folder.
    """
    out = Path(out)
    for src in map(Path, inputs):
        if _same(out, src):
            raise OutputExistsError(
                f"OUT {out} is the input {src}: {command} never modifies its input; give a "
                "new file name for OUT")
    if replace and out.is_dir():
        raise OutputExistsError(f"OUT {out} is a directory; give a file name for OUT")
    if os.path.lexists(out) and not replace:  # lexists: a dangling symlink is not free either
        raise OutputExistsError(
            f"OUT {out} already exists; {command} never replaces a file: give a new name, "
            "or delete it first to redo the run"
            + (f" (or {command} --force)" if command in _HAS_FORCE else ""))
    return out


# The commands with a --force that replaces an existing OUT (named in the refusal).
_HAS_FORCE = frozenset({"import-ros2", "import-csv"})


@contextlib.contextmanager
def new_file(out: Path | str, *, command: str, replace: bool = False) -> Iterator[Path]:
    """A temporary path beside ``out`` to write; linked to ``out`` when the block succeeds.

    Raises OutputExistsError if ``out`` appeared while writing (it is kept, the new file
    dropped), unless ``replace``: then it is replaced atomically, and only by a whole file.
    The temporary file is removed whatever happens.
    """
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fd, name = tempfile.mkstemp(dir=out.parent, prefix=f".{out.name}.", suffix=".part")
    os.close(fd)
    tmp = Path(name)
    try:
        yield tmp
        if replace:
            os.replace(tmp, out)
            return
        try:
            os.link(tmp, out)  # atomic, and fails instead of replacing an existing name
        except FileExistsError:
            raise OutputExistsError(
                f"OUT {out} appeared while {command} was writing; it was kept and nothing "
                "was written") from None
        except OSError:
            # No hard links here (FAT/exFAT cards, some network shares): rename, after one
            # last look, is the closest this filesystem offers.
            if os.path.lexists(out):
                raise OutputExistsError(
                    f"OUT {out} appeared while {command} was writing; it was kept") from None
            os.replace(tmp, out)
    finally:
        with contextlib.suppress(FileNotFoundError):
            tmp.unlink()
