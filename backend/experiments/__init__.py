"""The thesis's experiments as functions returning tables, and the report that draws them.

The names below load on first use (PEP 562), so ``backend.experiments.parts`` (the part
names ``gaitwise experiments --help`` lists) imports none of the experiments' libraries.
"""

from __future__ import annotations

from importlib import import_module
from typing import TYPE_CHECKING, Any

if TYPE_CHECKING:
    from backend.experiments.parts import PARTS, REPORT_PARTS
    from backend.experiments.report import write_report
    from backend.experiments.suite import headline, run_tables
    from backend.experiments.tables import Table
    from backend.experiments.thesis_values import THESIS

_WHERE = {"write_report": "report", "PARTS": "parts", "REPORT_PARTS": "parts",
          "headline": "suite", "run_tables": "suite", "Table": "tables",
          "THESIS": "thesis_values"}


def __getattr__(name: str) -> Any:
    if name not in _WHERE:
        raise AttributeError(f"module {__name__!r} has no attribute {name!r}")
    return getattr(import_module(f"{__name__}.{_WHERE[name]}"), name)


__all__ = ["PARTS", "REPORT_PARTS", "THESIS", "Table", "headline", "run_tables",
           "write_report"]
