"""Helpers for the API tests: the real app on a fast fake source and a scripted engine."""

from __future__ import annotations

import sys
from pathlib import Path
from typing import Any

from fastapi.testclient import TestClient

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))  # runtime_doubles

from runtime_doubles import FakeEngine, FakeSource  # noqa: E402

from backend.core.settings import Settings  # noqa: E402

TOKEN = "op-token"
AUTH = {"Authorization": f"Bearer {TOKEN}"}


class Clock:
    """Monotonic ns that tests can push forward (lease and override expiry)."""

    def __init__(self) -> None:
        import time

        self._real = time.monotonic_ns
        self.offset_ns = 0

    def __call__(self) -> int:
        return self._real() + self.offset_ns

    def advance(self, s: float) -> None:
        self.offset_ns += int(s * 1e9)


class Harness:
    def __init__(self, client: TestClient, source: FakeSource, engine: FakeEngine,
                 clock: Clock, settings: Settings) -> None:
        self.client, self.source, self.engine, self.clock = client, source, engine, clock
        self.settings = settings

    @property
    def runtime(self) -> Any:
        return self.client.app.state.ctx.runtime  # type: ignore[attr-defined]

    def audit(self) -> list[Any]:
        return list(self.runtime.control.audit_log)

    def refused(self) -> int:
        """Commands refused for their token (kept out of the audit log, counted)."""
        return self.runtime.control.refusals.total

    def lease(self, who: str = "alice", **body: Any) -> dict[str, str]:
        r = self.client.post("/api/v1/control/lease", json={"operator": who, **body},
                             headers=AUTH)
        assert r.status_code == 200, r.text
        return {**AUTH, "X-Lease-Id": r.json()["result"]["lease_id"]}

    def state(self) -> dict[str, Any]:
        return self.client.get("/api/v1/state").json()


def make_settings(tmp_path: Path, **kw: Any) -> Settings:
    # "testserver" is the Host of Starlette's TestClient; the console answers only to its own
    # host names (backend/api/guards.py).
    base: dict[str, Any] = {"token": TOKEN, "viser": False, "rerun": False, "record": False,
                            "allowed_hosts": ["testserver"],
                            "recordings_dir": tmp_path, "state_rate_hz": 50.0,
                            "lease_timeout_s": 10.0}
    return Settings(**{**base, **kw})
