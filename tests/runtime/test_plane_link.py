"""The link between the loop and the control-plane process: what the loop accepts from it.

The plane talks to clients, so the loop treats what it sends as input: JSON only, every field
checked, a size limit, a deadline after which a command is refused instead of applied late.
"""

from __future__ import annotations

import json
import socket
from collections.abc import Mapping
from typing import Any

from structlog.testing import capture_logs

from irb6_hil.runtime.config import RuntimeConfig
from irb6_hil.runtime.plane_commands import ForwardingQueue
from irb6_hil.runtime.plane_link import (
    COMMAND,
    MAX_MESSAGE_BYTES,
    REPLY,
    STATUS,
    TAKEN,
    PlaneLink,
    encode_json,
    link_pair,
)
from irb6_hil.task.config import TaskConfig


class FakeClock:
    def __init__(self) -> None:
        self.ns = 1_000_000_000

    def __call__(self) -> int:
        return self.ns


def _linked(clock: FakeClock) -> tuple[PlaneLink, socket.socket]:
    loop_end, plane_end = link_pair()
    link = PlaneLink(RuntimeConfig(control_plane_timeout_s=2.0), clock)
    link.adopt(loop_end)
    return link, plane_end


def _received(sock: socket.socket) -> list[bytes]:
    sock.setblocking(False)
    out = []
    while True:
        try:
            out.append(sock.recv(MAX_MESSAGE_BYTES))
        except BlockingIOError:
            return out


def test_commands_are_applied_once_and_replied_to_after_the_status() -> None:
    """A valid command is applied on poll, and the plane is told it was taken before it is
    applied; publish sends the status first, then the reply with the command's id; a command past
    its deadline is refused as expired, never applied (nor reported taken)."""
    clock = FakeClock()
    link, plane = _linked(clock)
    applied: list[tuple[str, dict[str, Any]]] = []

    def apply(name: str, args: Mapping[str, Any]) -> dict[str, Any]:
        applied.append((name, dict(args)))
        return {"ok": True, "state": "RUNNING"}

    plane.send(encode_json(COMMAND, {"id": 7, "cmd": "start", "args": {"x": 1},
                                     "deadline_ns": clock.ns + 10}))  # fmt: skip
    plane.send(encode_json(COMMAND, {"id": 8, "cmd": "tare", "args": {},
                                     "deadline_ns": clock.ns - 1}))  # fmt: skip
    assert link.poll(apply, 16) == 2
    assert applied == [("start", {"x": 1})]
    link.publish(lambda: {"state": "RUNNING", "cycles": 3})
    messages = _received(plane)
    assert [m[:1] for m in messages] == [TAKEN, STATUS, REPLY, REPLY]
    assert json.loads(messages[0][1:]) == {"id": 7}
    assert json.loads(messages[1][1:]) == {"state": "RUNNING", "cycles": 3}
    assert json.loads(messages[2][1:]) == {"id": 7, "reply": {"ok": True, "state": "RUNNING"}}
    expired = json.loads(messages[3][1:])
    assert expired["id"] == 8 and not expired["reply"]["ok"]
    assert "expired" in expired["reply"]["error"]
    assert link.expired == 1 and link.lost is None


def test_malformed_messages_are_logged_and_never_applied() -> None:
    """Not JSON, a command the loop does not run, fields of the wrong type, a message longer
    than the limit: each is logged (throttled) and dropped; the loop goes on."""
    clock = FakeClock()
    link, plane = _linked(clock)
    applied: list[str] = []
    bad = [
        COMMAND + b"{not json",
        encode_json(COMMAND, {"id": 1, "cmd": "shutdown", "args": {}, "deadline_ns": clock.ns}),
        encode_json(COMMAND, {"id": "1", "cmd": "stop", "args": {}, "deadline_ns": clock.ns}),
        encode_json(COMMAND, {"id": 1, "cmd": "stop", "args": [], "deadline_ns": clock.ns}),
        COMMAND + b"x" * (MAX_MESSAGE_BYTES + 10),
    ]
    for message in bad:
        plane.send(message)
    with capture_logs() as logs:
        link.poll(lambda name, args: applied.append(name) or {}, 16)
    assert applied == []
    assert any(e["event"] == "plane.bad_message" for e in logs)
    assert link.lost is None


def test_a_silent_or_closed_plane_is_lost_once() -> None:
    """No message for control_plane_timeout_s, or the link's end of file, marks the plane lost
    (counted once per plane); a new plane adopted clears it."""
    clock = FakeClock()
    link, plane = _linked(clock)
    link.poll(lambda n, a: {}, 1)
    clock.ns += 2_100_000_000
    link.poll(lambda n, a: {}, 1)
    assert link.lost is not None and "no word" in link.lost and link.losses == 1
    link.poll(lambda n, a: {}, 1)
    assert link.losses == 1
    loop_end, plane = link_pair()
    link.adopt(loop_end)
    link.poll(lambda n, a: {}, 1)
    assert link.lost is None
    plane.close()
    link.poll(lambda n, a: {}, 1)
    assert link.lost == "the control-plane process ended" and link.losses == 2


def test_the_plane_queue_sends_a_task_as_its_mapping_and_refuses_what_will_not_fit() -> None:
    """A start's validated TaskConfig crosses as its JSON mapping (the loop validates it again);
    once the loop says it took the command, the waiter can no longer give up on it; a command
    larger than the link takes is answered with an error at once, not sent."""
    sent: list[bytes] = []
    queue = ForwardingQueue(lambda m: sent.append(m) or True, 4, reply_timeout_s=5.0)
    pending = queue.submit("start", {"task_config": TaskConfig(), "task_name": "t.yaml"})
    assert pending is not None and not pending.done
    message = json.loads(sent[0][1:])
    assert message["cmd"] == "start" and message["args"]["task_config"] == TaskConfig().model_dump(
        mode="json"
    )
    queue.taken({"id": message["id"]})
    assert not pending.cancel()  # taken by the loop: the server waits for its reply
    queue.answer({"id": message["id"], "reply": {"ok": True}})
    assert pending.done and pending.reply == {"ok": True}
    huge = queue.submit("start", {"blob": "x" * MAX_MESSAGE_BYTES})
    assert huge is not None and huge.done and huge.reply is not None and not huge.reply["ok"]
    assert len(sent) == 1
    queue.close()
