"""GET /api/v1/health: is the loop alive, are frames flowing, which sinks are attached."""

from __future__ import annotations

import time
from typing import Any

from fastapi import APIRouter

from backend.api.deps import CtxDep

router = APIRouter(tags=["health"])


# async: answered on the event loop. A plain def would hop to the thread pool and back, two
# more threads to schedule and two GIL hand-overs, which under load were most of its latency.
# It only reads counters (no lock, no I/O), in C-level copies the runtime thread cannot tear.
@router.get("/health", summary="Liveness and the console's links")
async def health(ctx: CtxDep) -> dict[str, Any]:
    """``status`` is ``ok`` while frames flow, ``stalled`` during a sensor stall, ``idle``
    when the source ended. Lists the sinks (with their ``url`` where they have one: the viser
    view and the rerun viewer; ``failed``: messages the sink could not take, skipped, with the
    ``last_error``), the sinks ``dropped`` because they kept failing, the WebSocket hub's
    counters and the loop's frame latency (``deadline_misses``: frames handled later than one
    frame period after they arrived). ``recorder`` is the recording now (``status``
    ``recording``) or the last one that failed (``failed``, with ``reason``, ``path`` and the
    ``messages_kept`` that ``gaitwise recover`` would get), null when not recording."""
    rt = ctx.runtime
    status = "stalled" if rt.stalled else ("ok" if rt.running else "idle")
    sinks: list[dict[str, Any]] = []
    failures = rt.sink_failures
    for s in rt.sinks:
        name = str(getattr(s, "name", type(s).__name__))
        calls, total_ns, max_ns = rt.sink_stats.get(name, [0, 0, 0])
        failed = failures.get(name)
        sinks.append({"name": name, "url": getattr(s, "url", None), "messages": calls,
                      "mean_handle_us": round(total_ns / calls / 1e3, 1) if calls else None,
                      "max_handle_ms": round(max_ns / 1e6, 2),
                      "failed": failed.failed if failed else 0,
                      "last_error": failed.last_error if failed else None})
    return {
        "status": status, "source": rt.source_name, "frames": rt.frames,
        "pipeline": rt.engine is not None,
        "uptime_s": round(time.monotonic() - ctx.started_mono, 3),
        "state_rate_hz": ctx.settings.state_rate_hz, "sinks": sinks,
        "dropped_sinks": rt.dropped_sinks,
        "recorder": rt.recorder_status(),
        "viser_url": next((s["url"] for s in sinks if "viser" in str(s["name"]) and s["url"]),
                          None),
        "rerun_url": next((s["url"] for s in sinks if "rerun" in str(s["name"]) and s["url"]),
                          None),
        "ws": ctx.hub.stats(),
        "loop": rt.loop_stats.summary(),
    }
