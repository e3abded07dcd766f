"""Fixtures for the recording tests."""

from __future__ import annotations

import hashlib
from pathlib import Path

import pytest

from backend.recording.synthetic import write_run


def file_hash(path: Path) -> str:
    return hashlib.sha256(Path(path).read_bytes()).hexdigest()


@pytest.fixture
def run_file(tmp_path: Path) -> Path:
    path = tmp_path / "run.mcap"
    write_run(path)
    return path


@pytest.fixture
def hash_of():  # type: ignore[no-untyped-def]
    return file_hash
