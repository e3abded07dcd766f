"""The suite's Hypothesis profile (tests/conftest.py): derandomized, and it replays the
committed examples before it generates, without writing into the checkout."""

from __future__ import annotations

import os
from pathlib import Path

import pytest
from hypothesis import given, settings
from hypothesis import strategies as st
from hypothesis.database import (
    DirectoryBasedExampleDatabase,
    ReadOnlyDatabase,
    choices_to_bytes,
)
from hypothesis.internal.reflection import function_digest

EXAMPLES = Path(__file__).resolve().parent / ".hypothesis-examples"
pytestmark = pytest.mark.skipif(
    os.environ.get("GAITWISE_HYPOTHESIS_PROFILE", "ci") != "ci",
    reason="checks the default (ci) profile; another one was chosen")


def test_the_default_profile_is_derandomized_and_reads_the_committed_examples() -> None:
    current = settings.default
    assert settings.get_current_profile_name() == "ci"
    assert current.derandomize and current.deadline is None and current.print_blob
    db = current.database
    assert isinstance(db, ReadOnlyDatabase)  # a run never writes into the checkout
    assert repr(db) == repr(ReadOnlyDatabase(DirectoryBasedExampleDatabase(EXAMPLES)))


def test_a_stored_example_is_replayed_though_generation_would_never_find_it(
        tmp_path: Path) -> None:
    rare = 987_654_321  # one integer in 2**64: derandomized generation does not try it

    def body(x: int) -> None:
        assert x != rare

    stored = DirectoryBasedExampleDatabase(tmp_path)
    stored.save(function_digest(body), choices_to_bytes((rare,)))
    # The suite's profile, with this test's own examples in place of the committed ones.
    profile = settings(settings.default, database=ReadOnlyDatabase(stored), max_examples=20)
    check = profile(given(st.integers())(body))
    with pytest.raises(AssertionError):
        check()
    # ... and without the stored example the same derandomized run passes.
    settings(settings.default, database=None, max_examples=20)(given(st.integers())(body))()
