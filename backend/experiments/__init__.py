"""The thesis's experiments as functions returning tables, and the report that draws them."""

from backend.experiments.report import write_report
from backend.experiments.suite import PARTS, REPORT_PARTS, headline, run_tables
from backend.experiments.tables import Table
from backend.experiments.thesis_values import THESIS

__all__ = ["PARTS", "REPORT_PARTS", "THESIS", "Table", "headline", "run_tables",
           "write_report"]
