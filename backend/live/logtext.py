"""The event log in plain words: one line a person can read per command or event.

``describe(kind, msg)`` turns an audit record (``OperatorCommandMsg``) into e.g. ``override
to gait B for 30 s by ana - accepted`` and an operator event into its message with its
severity; ``LogBook`` keeps the latest records with the wall-clock time they were logged
(GET /api/v1/log and /api/v1/log.csv). The texts are plain text: a console must show them
as text (operator names and reasons are client input).
"""

from __future__ import annotations

import threading
import time
from collections import deque
from typing import Any

from pydantic import BaseModel

from backend.core.schemas import OperatorCommandMsg, OperatorEventMsg

LOG_TOPICS = {"/operator/command": "command", "/operator/event": "event"}
LOG_FILTERS = ("commands", "warnings", "mine")


def _num(value: Any, unit: str = "") -> str:
    if isinstance(value, bool) or not isinstance(value, int | float):
        return str(value)
    return f"{value:g}{unit}"


def _what(cmd: str, a: dict[str, Any]) -> str:
    """The command and its arguments in words (no operator, no outcome)."""
    if cmd == "override":
        expires = a.get("expires_s")
        return f"override to gait {a.get('gait', '?')}" + (
            f" for {_num(expires, ' s')}" if expires is not None else " (no expiry)")
    if cmd == "auto":
        if "expired_override" in a:
            return f"override of gait {a['expired_override']} expired: back to auto"
        return "back to auto"
    if cmd == "mode":
        target = f"{a.get('mode', '?')} ({a.get('gait') or 'its default gait'})"
        if a.get("armed"):
            return f"armed switch to {target} fired at the wave trough"
        return f"switch to {target}"
    if cmd == "arm_wave_switch":
        if "mode" not in a:
            return "disarm the wave switch"
        return f"arm the wave switch to {a['mode']} ({a.get('gait') or 'its default gait'})"
    if cmd == "lease":
        return "take the control lease" + (" by force" if a.get("force") else "")
    if cmd == "replay_load":
        speed = a.get("speed")
        rate = "as fast as possible" if speed is None else f"at {_num(speed)}x"
        return f"load replay {a.get('name', '?')} {rate}" + (" (paused)" if a.get("paused")
                                                              else "")
    if cmd == "replay_seek":
        return f"seek the replay to {_num(a.get('t_s'), ' s')}"
    if cmd == "replay_speed":
        return f"replay speed {_num(a.get('x'))}x"
    if cmd == "replay_loop":
        return f"replay loop {'on' if a.get('on') else 'off'}"
    if cmd == "replay_step":
        return f"step the replay one leg cycle {'forward' if a.get('cycles', 1) > 0 else 'back'}"
    if cmd == "alarm_ack":
        return f"acknowledge the {str(a.get('alarm', '?')).replace('_', ' ')} alarm"
    if cmd == "ack":
        latency = a.get("latency_ms")
        return f"robot ack of {a.get('of', 'a command')}" + (
            f" after {_num(latency, ' ms')}" if latency is not None else "")
    simple = {"halt": "HALT", "resume": "resume", "release": "release the control lease",
              "heartbeat": "lease heartbeat", "recording_start": "start a recording",
              "recording_stop": "stop the recording", "replay_play": "play the replay",
              "replay_pause": "pause the replay", "training_start": "start training",
              "name_terrain": "name a terrain"}
    words = simple.get(cmd, cmd.replace("_", " "))
    if cmd not in simple and a:
        words += " (" + ", ".join(f"{k}={v}" for k, v in a.items()) + ")"
    elif cmd == "name_terrain" and a:
        words = f"name {a.get('cluster', a.get('label', 'a terrain'))} as {a.get('name', '?')}"
    return words


def _words(cmd: str, args: dict[str, Any]) -> str:
    try:
        return _what(cmd, args)
    except Exception:  # odd arguments (a refused, malformed command): say them as they are
        return cmd.replace("_", " ") + (" (" + ", ".join(f"{k}={v}" for k, v in args.items())
                                        + ")" if args else "")


def command_text(msg: OperatorCommandMsg) -> str:
    """``<what> by <operator> - accepted`` / ``- refused: <why>``, and the reason."""
    if msg.command == "ack":
        return f"{_words('ack', dict(msg.args))}: {msg.ack or 'answered'}"
    text = f"{_words(msg.command, dict(msg.args))} by {msg.operator}"
    if msg.reason:
        text += f' ("{msg.reason}")'
    if msg.accepted:
        return text + " - accepted" + (" (sent, awaiting the robot's ack)"
                                       if msg.ack == "pending" else "")
    return text + f" - refused: {msg.refusal or msg.code}"


def describe(kind: str, msg: BaseModel) -> str:
    """One plain-words line for a log record."""
    if isinstance(msg, OperatorCommandMsg):
        return command_text(msg)
    if isinstance(msg, OperatorEventMsg):
        return msg.message if msg.severity == "info" else f"{msg.severity}: {msg.message}"
    return kind


def matches(kind: str, msg: BaseModel, how: str | None, operator: str | None) -> bool:
    """Whether a record passes ``?filter=`` (commands | warnings | mine)."""
    if how is None:
        return True
    if how == "commands":
        return kind == "command"
    if how == "warnings":
        if isinstance(msg, OperatorEventMsg):
            return msg.severity in ("warning", "error")
        return isinstance(msg, OperatorCommandMsg) and not msg.accepted
    return isinstance(msg, OperatorCommandMsg) and operator is not None \
        and msg.operator == operator


class LogBook:
    """The latest commands and events with the wall-clock time each was logged."""

    def __init__(self, maxlen: int = 500) -> None:
        self._items: deque[tuple[str, BaseModel, int]] = deque(maxlen=maxlen)
        self._lock = threading.Lock()

    def add(self, topic: str, msg: BaseModel) -> None:
        kind = LOG_TOPICS.get(topic)
        if kind is not None:
            with self._lock:
                self._items.append((kind, msg, time.time_ns()))

    def records(self, *, limit: int, how: str | None = None,
                operator: str | None = None) -> list[dict[str, Any]]:
        """The last ``limit`` records passing the filter, oldest first:
        ``{"type", "data", "text", "wall_ns"}``."""
        with self._lock:
            items = list(self._items)
        kept = [it for it in items if matches(it[0], it[1], how, operator)][-limit:]
        return [{"type": kind, "data": msg.model_dump(mode="json"), "text": describe(kind, msg),
                 "wall_ns": wall} for kind, msg, wall in kept]
