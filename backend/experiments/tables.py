"""A small result table: what every experiment function returns.

An experiment returns named columns of equal length plus scalar ``meta`` (settings and
headline numbers), so the command line can print it as JSON and the report can plot it and
render it as markdown without knowing which experiment made it.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np


def to_plain(value: Any) -> Any:
    """numpy scalars and arrays to plain JSON types (NaN -> None)."""
    if isinstance(value, dict):
        return {str(k): to_plain(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [to_plain(v) for v in value]
    if isinstance(value, np.ndarray):
        return [to_plain(v) for v in value.tolist()]
    if isinstance(value, np.generic):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


@dataclass(slots=True)
class Table:
    """Columns of equal length with a name and scalar metadata.

    Attributes
    ----------
    name : str
        Experiment id, e.g. ``"fig_5_13"``.
    columns : dict[str, list]
        Column name -> values (all the same length).
    meta : dict
        Settings (seed, sizes) and derived headline numbers.
    """

    name: str
    columns: dict[str, list[Any]]
    meta: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        lengths = {k: len(v) for k, v in self.columns.items()}
        if len(set(lengths.values())) > 1:
            raise ValueError(f"table {self.name!r}: columns differ in length: {lengths}")
        self.columns = {k: list(v) for k, v in self.columns.items()}

    def __len__(self) -> int:
        return len(next(iter(self.columns.values()))) if self.columns else 0

    def col(self, name: str) -> np.ndarray:
        """One column as an array; ValueError naming the columns if missing."""
        if name not in self.columns:
            raise ValueError(f"table {self.name!r} has no column {name!r}; "
                             f"columns: {list(self.columns)}")
        return np.asarray(self.columns[name])

    def where(self, **equal: Any) -> Table:
        """The rows whose columns equal the given values."""
        keep = np.ones(len(self), dtype=bool)
        for k, v in equal.items():
            keep &= self.col(k) == v
        idx = np.flatnonzero(keep)
        return Table(self.name, {k: [c[i] for i in idx] for k, c in self.columns.items()},
                     dict(self.meta))

    def to_dict(self) -> dict[str, Any]:
        return {"name": self.name, "columns": to_plain(self.columns), "meta": to_plain(self.meta)}

    def to_markdown(self, *, columns: Sequence[str] | None = None, digits: int = 3,
                    max_rows: int = 40) -> str:
        """A markdown table of (some) columns, numbers rounded to ``digits``."""
        names = list(columns) if columns is not None else list(self.columns)
        lines = ["| " + " | ".join(names) + " |", "|" + "---|" * len(names)]
        for i in range(min(len(self), max_rows)):
            cells = []
            for n in names:
                v = to_plain(self.columns[n][i])
                cells.append(f"{v:.{digits}g}" if isinstance(v, float) else str(v))
            lines.append("| " + " | ".join(cells) + " |")
        if len(self) > max_rows:
            lines.append(f"| ... {len(self) - max_rows} more rows |" + " |" * (len(names) - 1))
        return "\n".join(lines)
