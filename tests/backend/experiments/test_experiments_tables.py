"""The result Table every experiment returns."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from backend.experiments.tables import Table, to_plain


def test_columns_must_have_equal_length() -> None:
    with pytest.raises(ValueError, match="differ in length"):
        Table("t", {"a": [1, 2], "b": [1]})


def test_where_col_and_markdown() -> None:
    t = Table("t", {"ts": [2, 2, 3], "err": [0.5, 0.25, 0.125]}, {"seed": 0})
    sub = t.where(ts=2)
    assert sub.col("err").tolist() == [0.5, 0.25] and sub.meta == {"seed": 0}
    md = t.to_markdown(max_rows=2)
    assert md.splitlines()[0] == "| ts | err |" and "1 more rows" in md
    with pytest.raises(ValueError, match="columns: \\['ts', 'err'\\]"):
        t.col("nope")


def test_to_dict_is_plain_json() -> None:
    t = Table("t", {"x": [np.float64(1.5), math.nan]}, {"m": np.arange(2), "k": {1: np.int64(3)}})
    d = t.to_dict()
    assert json.loads(json.dumps(d)) == {"name": "t", "columns": {"x": [1.5, None]},
                                         "meta": {"m": [0, 1], "k": {"1": 3}}}
    assert to_plain((np.bool_(True),)) == [True]
