"""The control socket's wire format: JSON lines, the command names, task files.

Requests are one JSON object per line: ``{"cmd": "status"}``, ``{"cmd": "start", "task": PATH}``,
``{"cmd": "stop"}``, ``{"cmd": "reset"}``, ``{"cmd": "recover"}``, ``{"cmd": "tare"}``; an optional
``"id"`` is echoed back.
Every reply is one line, ``{"ok": true, ...}`` or ``{"ok": false, "error": "..."}``.
"""

from __future__ import annotations

import json
from pathlib import Path
from typing import Any

import numpy as np

from irb6_hil.config.loader import read_yaml, validate
from irb6_hil.errors import ConfigError
from irb6_hil.task.config import TaskConfig

LOOP_COMMANDS = ("start", "stop", "reset", "recover", "tare")  # applied by the loop thread
KNOWN_COMMANDS = ("status", *LOOP_COMMANDS)


def json_default(value: Any) -> Any:
    """Turn numpy values (and anything else odd) into plain JSON values."""
    if isinstance(value, np.generic):
        return value.item()
    if isinstance(value, np.ndarray):
        return value.tolist()
    if isinstance(value, tuple | set | frozenset):
        return list(value)
    return str(value)


def encode_reply(reply: dict[str, Any]) -> bytes:
    """One reply line."""
    return json.dumps(reply, default=json_default, separators=(",", ":")).encode() + b"\n"


def load_task_file(path_text: Any) -> dict[str, Any]:
    """Read and validate a task file: a TaskConfig mapping, or a config file with a ``task`` key."""
    if not isinstance(path_text, str) or not path_text:
        raise ConfigError("'task' must be a file path")
    path = Path(path_text)
    if not path.is_absolute():
        raise ConfigError(
            f"task path {path_text!r} must be absolute (the daemon's cwd is not yours)"
        )
    data = read_yaml(path)
    section = data["task"] if isinstance(data.get("task"), dict) else data
    task = validate(TaskConfig, section, str(path))
    return {"task_path": str(path), "task_config": task}
