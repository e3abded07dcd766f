"""GET /api/v1/state: the console state snapshot (the same model /ws sends as ``state``);
GET /api/v1/log (and log.csv): the recent commands and events, in plain words too."""

from __future__ import annotations

import csv
import io
from datetime import UTC, datetime
from typing import Annotated, Any, Literal

from fastapi import APIRouter, Header, HTTPException, Query
from fastapi.responses import Response

from backend.api.deps import RuntimeDep
from backend.core.schemas import StateMsg

router = APIRouter(tags=["state"])

LogFilter = Literal["commands", "warnings", "mine"]
Limit = Annotated[int, Query(ge=1, le=500, description="records, 1..500 (the latest)")]
Filter = Annotated[LogFilter | None, Query(
    alias="filter", description="commands (operator commands only), warnings (warning and "
    "error events, refused commands) or mine (the commands of the X-Operator name)")]
Operator = Annotated[str | None, Header(alias="X-Operator", description="your operator name "
                                                                         "(for filter=mine)")]


@router.get("/state", response_model=StateMsg, summary="The console state now")
def get_state(runtime: RuntimeDep) -> StateMsg:
    """Gait, mode, control (auto / override with countdown / halted), terrain estimate and
    truth, power, heave, lease, recording and replay. Anyone may read it; no token needed."""
    return runtime.state()


def _records(runtime: Any, limit: int, how: str | None, operator: str | None
             ) -> list[dict[str, Any]]:
    name = (operator or "").strip()
    if how == "mine" and not name:
        raise HTTPException(422, "filter=mine needs your operator name in the X-Operator "
                            "header (the name you took the lease with)")
    return list(runtime.logbook.records(limit=limit, how=how, operator=name or None))


@router.get("/log", summary="Recent operator commands and events")
def get_log(runtime: RuntimeDep, limit: Limit = 200, how: Filter = None,
            operator: Operator = None) -> list[dict[str, Any]]:
    """The last ``limit`` audit records (``command``) and operator events (``event``), oldest
    first, as /ws messages ``{"type", "data"}`` plus ``text`` (the record in plain words,
    e.g. ``override to gait B for 30 s by ana - accepted``) and ``wall_ns`` (when it was
    logged, UTC ns): what a console shows in its event log when it connects. The recording
    holds all of them. Unauthenticated refusals are never here (they are counted)."""
    return _records(runtime, limit, how, operator)


# A spreadsheet runs a cell that starts with one of these as a formula (CSV injection).
_FORMULA_START = ("=", "+", "-", "@", "\t", "\r")
CSV_COLUMNS = ("wall_time_utc", "wall_ns", "run_t_s", "type", "what", "severity", "operator",
               "accepted", "text")


def csv_cell(value: Any) -> str:
    """A CSV cell that a spreadsheet shows as text: a leading = + - @ (or tab, CR) gets a
    quote in front, so client text (names, reasons) can never run as a formula."""
    text = "" if value is None else str(value)
    return "'" + text if text.startswith(_FORMULA_START) else text


def _csv_row(rec: dict[str, Any]) -> list[str]:
    data, wall = rec["data"], int(rec["wall_ns"])
    iso = datetime.fromtimestamp(wall / 1e9, UTC).isoformat(timespec="milliseconds")
    command = rec["type"] == "command"
    row = [iso, wall, f"{int(data.get('t_ns', 0)) / 1e9:.3f}", rec["type"],
           data.get("command") if command else data.get("kind"),
           ("info" if data.get("accepted") else "warning") if command else data.get("severity"),
           data.get("operator", "") if command else "",
           ("yes" if data.get("accepted") else "no") if command else "", rec["text"]]
    return [csv_cell(v) for v in row]


@router.get("/log.csv", summary="The event log as CSV", response_class=Response,
            responses={200: {"content": {"text/csv": {}}}})
def get_log_csv(runtime: RuntimeDep, limit: Limit = 500, how: Filter = None,
                operator: Operator = None) -> Response:
    """The same records as GET /api/v1/log (same ``limit`` and ``filter``), one row each:
    wall time (UTC), run time, type, command or event kind, severity, operator, accepted and
    the plain-words text. Cells a spreadsheet would run as a formula are quoted."""
    out = io.StringIO()
    writer = csv.writer(out, lineterminator="\r\n")
    writer.writerow(CSV_COLUMNS)
    for rec in _records(runtime, limit, how, operator):
        writer.writerow(_csv_row(rec))
    return Response(out.getvalue(), media_type="text/csv; charset=utf-8",
                    headers={"Content-Disposition": 'attachment; filename="gaitwise-log.csv"'})
