"""One check for every command-line refusal: exit 2 and exactly one line, never a traceback.

Import with ``sys.path`` pointing at ``tests/`` (the test folders have no packages).
"""

from __future__ import annotations

from collections.abc import Sequence

import pytest

from backend.cli import main


def assert_one_line_error(err: str, *says: str) -> str:
    """``err`` is exactly ``gaitwise: error: ...\\n`` and mentions every one of ``says``."""
    assert err.startswith("gaitwise: error: "), err
    assert err.endswith("\n") and err.count("\n") == 1, f"not one line:\n{err}"
    assert "Traceback" not in err, err
    for text in says:
        assert text in err, f"{text!r} not in {err!r}"
    return err


def assert_refused(argv: Sequence[str], capsys: pytest.CaptureFixture[str], *says: str) -> str:
    """Run ``gaitwise argv`` in-process: exit 2 and one error line mentioning ``says``."""
    code = main(list(argv))
    err = capsys.readouterr().err
    assert code == 2, f"exit {code}, stderr {err!r}"
    return assert_one_line_error(err, *says)
