"""decode_json_payloads: the fast parser gives what ``json`` gives, and hands it what it refuses."""

from __future__ import annotations

import json
import math

import pytest

from backend.recording.errors import RecordingError
from backend.recording.reader import decode_json_payloads


def test_same_values_as_json_floats_ints_and_nulls() -> None:
    payloads = [json.dumps({"t_ns": 2**62 + 1, "x": [0.1, -0.0, 1e-320, 1.7976931348623157e308,
                                                    None, 3], "s": "é\u2603"}).encode(),
                b'{"t_ns": 123456789012345678901234567890, "x": [5E-324]}']
    got = decode_json_payloads(payloads, topic="/robot/sensors")
    assert repr(got) == repr([json.loads(p) for p in payloads])  # repr: same types and bits


def test_what_only_json_reads_still_reads() -> None:
    # NaN / Infinity tokens, a float beyond range, a lone surrogate: msgspec refuses them.
    payloads = [b'{"x": NaN, "y": -Infinity}', b'{"x": 1e400}', b'{"s": "\\ud800"}']
    got = decode_json_payloads(payloads, topic="/robot/sensors")
    assert math.isnan(got[0]["x"]) and got[0]["y"] == -math.inf
    assert got[1]["x"] == math.inf and got[2]["s"] == "\ud800"


def test_a_broken_message_is_named() -> None:
    with pytest.raises(RecordingError, match="message 1 on /robot/sensors is not valid JSON"):
        decode_json_payloads([b'{"x": 1}', b'{"x": ', b'{"x": 2}'], topic="/robot/sensors")
