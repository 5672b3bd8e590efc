"""Task text from a ``start`` request: parsed and validated outside the daemon's interpreter.

No thread of the daemon parses YAML: even bounded, a 32 kB document costs PyYAML most of a second
of interpreter time, and a thread holding the interpreter lock that long delays the loop thread
(see :mod:`irb6_hil.runtime.task_worker`). The :class:`TaskValidator` thread passes one job at a
time to a checker process and waits; a second ``start`` meanwhile is refused as busy. There the
text goes through :func:`validate_task_text`: :func:`load_yaml_text` (size, depth, aliases and
alias expansion bounded, NUL and non-text refused), then strictly into a TaskConfig, whose
mapping the daemon validates once more. Error messages name the rule that failed and where
(line, column, key path), never quote the text.
"""

from __future__ import annotations

import contextlib
import json
import queue
import re
import select
import subprocess
import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import structlog
import yaml
from pydantic import ValidationError

from irb6_hil.config.loader import validate
from irb6_hil.config.safe_yaml import load_yaml_text, read_text_file
from irb6_hil.errors import ConfigError
from irb6_hil.runtime.protocol import MAX_TASK_BYTES, TaskText
from irb6_hil.runtime.realtime import set_thread_name
from irb6_hil.task.config import TaskConfig

_log = structlog.get_logger("irb6_hil.runtime.task_text")
MAX_ERROR_CHARS = 2000
TASK_CHECK_TIMEOUT_S = 10.0  # the checker's start-up on a loaded machine included
_KEY = re.compile(r"[A-Za-z_][A-Za-z0-9_]{0,63}")


def validate_task_text(task: TaskText) -> TaskConfig:
    """The TaskConfig in ``task.text``: a task mapping, or a config file with a ``task`` key."""
    source = f"task {task.name!r}"
    try:
        data = load_yaml_text(task.text, source)
    except ConfigError as err:
        raise ConfigError(_without_snippet(err, source)) from None
    if isinstance(data, dict) and isinstance(data.get("task"), dict):
        data = data["task"]
    if data is None:
        data = {}
    if not isinstance(data, dict):
        raise ConfigError(f"{source}: the top level must be a mapping, got {type(data).__name__}")
    try:
        return validate(TaskConfig, data, source)
    except ConfigError as err:
        raise ConfigError(_bounded(_without_inputs(err, source))) from None


def read_task_file(path: Path) -> TaskText:
    """The client side: a task file's text, refused unless a regular UTF-8 file of at most
    MAX_TASK_BYTES (so a FIFO, a device or a binary file fails here, in the operator's shell)."""
    content = read_text_file(path, MAX_TASK_BYTES)
    try:
        text = content.decode("utf-8")
    except UnicodeDecodeError as err:
        raise ConfigError(f"{path}: not UTF-8 text (byte {err.start})") from None
    return TaskText(path.name, text)


def _without_snippet(err: ConfigError, source: str) -> str:
    """PyYAML's messages quote the offending line; keep only the problem and its position."""
    cause = err.__cause__
    if isinstance(cause, yaml.MarkedYAMLError):
        mark = cause.problem_mark
        where = f" at line {mark.line + 1}, column {mark.column + 1}" if mark else ""
        return f"{source}: not valid YAML: {cause.problem or cause.context}{where}"
    return _bounded(str(err))


def _without_inputs(err: ConfigError, source: str) -> str:
    """One line per problem, key path and rule, without the offending value."""
    cause = err.__cause__
    if not isinstance(cause, ValidationError):
        return str(err)
    lines = []
    for problem in cause.errors():
        location = ".".join(_key(part) for part in problem["loc"]) or "(top level)"
        message = "unknown key" if problem["type"] == "extra_forbidden" else problem["msg"]
        lines.append(f"{source}: {location}: {message}")
    return "\n".join(lines)


def _key(part: str | int) -> str:
    """A key as written when it looks like one (a typo is worth showing), else a placeholder,
    so that a file of other lines (``user:hash:...:`` reads as a key) is never repeated."""
    text = str(part)
    return text if _KEY.fullmatch(text) else "<a key that is no task setting>"


def _bounded(message: str) -> str:
    if len(message) <= MAX_ERROR_CHARS:
        return message
    return message[:MAX_ERROR_CHARS] + " ... (message cut)"


@dataclass(slots=True)
class ValidationJob:
    """A task text on its way through the validator; ``done`` once ``task`` or ``error`` is set."""

    text: TaskText
    done: bool = False
    task: TaskConfig | None = None
    error: str = ""


class TaskValidator:
    """One thread that hands task texts, one at a time, to the task checker process
    (:mod:`irb6_hil.runtime.task_worker`) and waits for its answer in ``select``, without the
    interpreter lock; ``wake`` is called after each. The checker starts with the first job (its
    start-up counts in ``timeout_s``). A checker that dies or takes longer than ``timeout_s`` is
    killed, the job refused, and a new checker started for the next one."""

    def __init__(self, wake: Callable[[], None], timeout_s: float = TASK_CHECK_TIMEOUT_S) -> None:
        self._wake = wake
        self._timeout_s = timeout_s
        self._jobs: queue.Queue[ValidationJob | None] = queue.Queue(maxsize=1)
        self._thread: threading.Thread | None = None
        self._worker: subprocess.Popen[bytes] | None = None
        self.validated = 0
        self.workers_started = 0

    def start(self) -> None:
        """Start the thread. The checker process starts with the first task text: most runs
        start the configured task and never need it, and its imports cost a second of CPU."""
        self._thread = threading.Thread(target=self._run, name="irb6-task-check", daemon=True)
        self._thread.start()

    def stop(self, timeout_s: float = 2.0) -> None:
        """End the thread after the job in hand, and the checker. May be called twice."""
        if self._thread is None:
            return
        with contextlib.suppress(queue.Full):  # a daemon thread: the process is ending anyway
            self._jobs.put(None, timeout=timeout_s)
        self._thread.join(timeout_s)
        self._thread = None

    @property
    def alive(self) -> bool:
        """The validator thread runs."""
        return self._thread is not None and self._thread.is_alive()

    def submit(self, text: TaskText) -> ValidationJob | None:
        """Queue ``text``; None while another job is waiting or the thread has ended."""
        if self._thread is None or not self._thread.is_alive():
            return None
        job = ValidationJob(text)
        try:
            self._jobs.put_nowait(job)
        except queue.Full:
            return None
        return job

    def _run(self) -> None:
        set_thread_name("irb6-task-check")
        try:
            while (job := self._jobs.get()) is not None:
                self._check(job)
        finally:
            self._kill()

    def _check(self, job: ValidationJob) -> None:
        try:
            job.task = self._ask(job.text)
        except ConfigError as err:
            job.error = str(err)
        except Exception as err:  # a bug: refuse this one, keep the thread
            _log.error("task_text.validation_failed", name=job.text.name, error=repr(err),
                       exc_info=True)  # fmt: skip
            job.error = f"task {job.text.name!r}: refused ({type(err).__name__})"
        finally:
            self.validated += 1
            job.done = True
            self._wake()

    def _ask(self, text: TaskText) -> TaskConfig:
        try:
            worker = self._worker if self._worker is not None else self._spawn()
        except OSError as err:
            raise ConfigError(
                f"task {text.name!r}: refused: the task checker cannot start ({err.strerror})"
            ) from err
        assert worker.stdin is not None and worker.stdout is not None
        request = {"name": text.name, "yaml": text.text}
        line, why = b"", "failed"
        try:
            worker.stdin.write(json.dumps(request, ensure_ascii=False).encode() + b"\n")
            worker.stdin.flush()
            ready, _, _ = select.select([worker.stdout], [], [], self._timeout_s)
            if ready:
                line = worker.stdout.readline(1 << 20)
            else:
                why = "took too long"
        except (OSError, ValueError):  # a dead checker: broken pipe
            pass
        if not line.endswith(b"\n"):
            self._kill()
            raise ConfigError(f"task {text.name!r}: refused: the task checker {why}")
        reply = json.loads(line)
        if not reply.get("ok"):
            raise ConfigError(str(reply.get("error", "refused")))
        return validate(TaskConfig, reply["task"], f"task {text.name!r}")

    def _spawn(self) -> subprocess.Popen[bytes]:
        command = [sys.executable, "-m", "irb6_hil.runtime.task_worker"]
        self._worker = subprocess.Popen(
            command, stdin=subprocess.PIPE, stdout=subprocess.PIPE, close_fds=True
        )
        self.workers_started += 1
        return self._worker

    def _kill(self) -> None:
        worker, self._worker = self._worker, None
        if worker is None:
            return
        with contextlib.suppress(OSError):
            worker.kill()
        worker.wait()
        for pipe in (worker.stdin, worker.stdout):
            if pipe is not None:
                with contextlib.suppress(OSError):
                    pipe.close()
