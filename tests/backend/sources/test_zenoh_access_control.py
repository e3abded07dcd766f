"""Zenoh's access control through ``--zenoh-config FILE`` (the README's robot link): two real
sessions on loopback, opened the way the link opens them (``open_session``), the robot's
config denying a ``put`` on the gaitwise command key. A command put by the console never
reaches the robot's subscriber, while a put on another key, sent after it on the same link,
does; with the same file's ``access_control.enabled`` false the commands arrive (so the test
can see one arrive).

Keys as in eclipse-zenoh 1.10's config (``access_control``: ``enabled``,
``default_permission``, ``rules`` [id, messages, flows, permission, key_exprs],
``subjects`` [id, interfaces], ``policies`` [id, rules, subjects])."""

from __future__ import annotations

import json
import socket
import threading
import time
from pathlib import Path
from typing import Any

import pytest

from backend.sources.robot_profile import load_profile
from backend.sources.zenoh_link import open_session

COMMAND_KEY = load_profile(None).key(load_profile(None).topics.command)
OTHER_KEY = "gaitwise/acl_probe"


def _free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def _deny_command_config(folder: Path, *, enabled: bool) -> Path:
    path = folder / "robot.json5"
    path.write_text(json.dumps({
        "scouting": {"multicast": {"enabled": False}, "gossip": {"enabled": False}},
        "access_control": {
            "enabled": enabled,
            "default_permission": "allow",
            "rules": [{"id": "no-remote-commands", "messages": ["put", "delete"],
                       "flows": ["ingress"], "permission": "deny",
                       "key_exprs": [COMMAND_KEY]}],
            "subjects": [{"id": "loopback", "interfaces": ["lo"]}],
            "policies": [{"id": "robot", "rules": ["no-remote-commands"],
                          "subjects": ["loopback"]}],
        },
    }))
    return path


def _wait(pred: Any, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while not pred():
        if time.monotonic() > deadline:
            return False
        time.sleep(0.005)
    return True


@pytest.mark.parametrize("deny", [True, False], ids=["rule-enabled", "same-file-disabled"])
def test_an_access_control_rule_stops_a_command_put_from_reaching_the_robot(
        tmp_path: Path, deny: bool) -> None:
    assert COMMAND_KEY == "gaitwise/command"
    port = _free_port()
    robot = open_session(listen=[f"tcp/127.0.0.1:{port}"],
                         config_file=_deny_command_config(tmp_path, enabled=deny))
    console = open_session(connect=[f"tcp/127.0.0.1:{port}"])
    lock = threading.Lock()
    got: dict[str, list[bytes]] = {COMMAND_KEY: [], OTHER_KEY: []}

    def on_sample(sample: Any) -> None:
        with lock:
            got[str(sample.key_expr)].append(sample.payload.to_bytes())

    subs = [robot.declare_subscriber(k, on_sample) for k in (COMMAND_KEY, OTHER_KEY)]
    try:
        probe = console.declare_publisher(OTHER_KEY)
        command = console.declare_publisher(COMMAND_KEY)
        # The sessions have met once a probe arrives (puts before that go nowhere, with or
        # without the rule), and the command publisher has a route once it matches the
        # robot's subscriber: a probe's arrival alone did not say so (on a busy machine all
        # five commands of the rule-disabled case were once dropped at the console). The
        # rule denies puts, not the subscriber's declaration, so it matches in both cases.
        deadline = time.monotonic() + 20.0
        while not got[OTHER_KEY]:
            assert time.monotonic() < deadline, "the two sessions never met on loopback"
            probe.put(b"hello")
            _wait(lambda: bool(got[OTHER_KEY]), 0.05)
        assert _wait(lambda: command.matching_status.matching, 20.0), \
            "the command publisher never matched the robot's subscriber"
        for i in range(5):
            command.put(b"override B %d" % i)
        probe.put(b"after the commands")  # same link, same priority: arrives after them
        assert _wait(lambda: got[OTHER_KEY][-1] == b"after the commands", 20.0), \
            "the probe sent after the commands never arrived"
        with lock:
            commands = list(got[COMMAND_KEY])
    finally:
        for s in subs:
            s.undeclare()
        console.close()
        robot.close()
    if deny:
        assert commands == []
    else:
        assert commands == [b"override B %d" % i for i in range(5)]
