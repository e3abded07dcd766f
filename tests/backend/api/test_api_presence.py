"""StateMsg.presence: the lease holder and the watchers, visible to all (issue 12)."""

from __future__ import annotations

from api_harness import Harness
from runtime_doubles import wait


def test_presence_counts_ws_clients_and_names_the_holder(h: Harness) -> None:
    assert h.state()["presence"] == {"holder": None, "watchers": 0, "clients": 0}
    with h.client.websocket_connect("/ws?types=state") as a, \
            h.client.websocket_connect("/ws?types=state"):
        a.receive_text()
        wait(lambda: h.state()["presence"]["clients"] == 2)
        assert h.state()["presence"] == {"holder": None, "watchers": 2, "clients": 2}
        h.lease("ana")
        assert h.state()["presence"] == {"holder": "ana", "watchers": 1, "clients": 2}
    wait(lambda: h.state()["presence"]["clients"] == 0)
    assert h.state()["presence"] == {"holder": "ana", "watchers": 0, "clients": 0}
