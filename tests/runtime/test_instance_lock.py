"""One daemon per robot, one writer per log: the instance lock, run directories, log files.

The lock is the kernel's flock; a "second daemon" here is a second open file description (what a
second process gets), and once a real child process, so the refusal must name another pid.
"""

from __future__ import annotations

import os
import subprocess
import sys
from datetime import UTC, datetime
from pathlib import Path
from typing import Any

import pytest

from irb6_hil.config.loader import validate
from irb6_hil.drivers.config import DriversConfig
from irb6_hil.record import RecordConfig
from irb6_hil.record.recorder import Recorder, RecorderError, claim_run_directory
from irb6_hil.runtime.instance_lock import (
    RECORD_LOCK_NAME,
    InstanceLock,
    InstanceLockError,
    LockTarget,
    lock_targets,
)


def _drivers(**data: Any) -> DriversConfig:
    return validate(DriversConfig, data, "test")


@pytest.mark.parametrize(
    ("drivers", "names"),
    [
        ({}, [RECORD_LOCK_NAME]),  # sim-daq: nothing but the record directory is shared
        ({"force_sensor": "jr3-mock", "actuator": "sim-daq"}, [RECORD_LOCK_NAME]),
        ({"actuator": "can", "force_sensor": "can"}, [RECORD_LOCK_NAME]),  # virtual: in-process
        (
            {"actuator": "socketcan", "force_sensor": "socketcan", "can": {"channel": "vcan0"}},
            ["can-socketcan-vcan0.lock"],
        ),
        (
            {"actuator": "can", "force_sensor": "jr3",
             "can": {"interface": "socketcan", "channel": "can0"},
             "jr3": {"pci": {"pci_address": "0000:03:00.0"}}},
            ["can-socketcan-can0.lock", "jr3-0000:03:00.0.lock"],
        ),
        ({"actuator": "can", "can": {"interface": "pcan", "channel": "PCAN/USBBUS1"}},
         ["can-pcan-PCAN_USBBUS1.lock"]),  # a "/" in a channel never leaves the directory
    ],
)  # fmt: skip
def test_locks_are_named_after_the_hardware(
    tmp_path: Path, drivers: dict[str, Any], names: list[str]
) -> None:
    """CAN backends lock their bus, the JR3 its PCI address, a simulated setup its record
    directory; hardware locks live in the lock directory."""
    record = RecordConfig(directory=str(tmp_path / "logs"))
    targets = lock_targets(_drivers(**drivers), record, tmp_path / "locks")
    assert [t.path.name for t in targets] == names
    for target in targets:
        expected = tmp_path / ("logs" if target.path.name == RECORD_LOCK_NAME else "locks")
        assert target.path.parent == expected


def test_a_simulated_setup_without_recording_shares_nothing(tmp_path: Path) -> None:
    """sim-daq with recording off has no shared resource: no lock to take."""
    record = RecordConfig(directory=str(tmp_path), enabled=False)
    assert lock_targets(_drivers(), record, tmp_path) == []


def test_a_second_holder_is_refused_with_the_first_pid(tmp_path: Path) -> None:
    """While one InstanceLock holds a target, another is refused; the message names the
    resource, the lock file and the holder's pid; after release it can be taken again."""
    target = LockTarget(tmp_path / "can-socketcan-can0.lock", "CAN bus socketcan:can0")
    with InstanceLock([target]):
        assert target.path.read_text() == f"{os.getpid()}\n"
        with pytest.raises(InstanceLockError) as info:
            InstanceLock([target]).acquire()
        message = str(info.value)
        assert f"(pid {os.getpid()})" in message
        assert "CAN bus socketcan:can0" in message and str(target.path) in message
    assert target.path.exists()  # never removed: removing a flock'ed file breaks the lock
    with InstanceLock([target]):
        pass


def test_a_lock_held_by_another_process_names_its_pid(tmp_path: Path) -> None:
    """A real child process holds the lock: the refusal names the child's pid."""
    target = LockTarget(tmp_path / "x.lock", "record directory x")
    holder = subprocess.Popen(
        [sys.executable, "-c", _HOLD, str(target.path)],
        stdin=subprocess.PIPE, stdout=subprocess.PIPE, text=True,
    )  # fmt: skip
    try:
        assert holder.stdout is not None
        lines = (line.strip() for line in iter(holder.stdout.readline, ""))
        assert "held" in lines  # after structlog's own line
        with pytest.raises(InstanceLockError, match=rf"\(pid {holder.pid}\) already drives"):
            InstanceLock([target]).acquire()
    finally:
        holder.communicate("", timeout=30)
    with InstanceLock([target]):  # the kernel released it when the holder exited
        pass


_HOLD = """
import sys
from pathlib import Path
from irb6_hil.runtime.instance_lock import InstanceLock, LockTarget
with InstanceLock([LockTarget(Path(sys.argv[1]), "x")]):
    print("held", flush=True)
    sys.stdin.read()
"""


def test_all_or_none(tmp_path: Path) -> None:
    """When the second of two locks is taken by someone else, the first is given back."""
    first = LockTarget(tmp_path / "a.lock", "a")
    second = LockTarget(tmp_path / "b.lock", "b")
    with InstanceLock([second]):
        with pytest.raises(InstanceLockError):
            InstanceLock([first, second]).acquire()
        with InstanceLock([first]):  # free again
            pass


def test_a_symlink_planted_as_the_lock_file_is_refused(tmp_path: Path) -> None:
    """The lock file is opened with O_NOFOLLOW: a symlink there does not get its target
    truncated."""
    victim = tmp_path / "victim"
    victim.write_text("precious")
    (tmp_path / "x.lock").symlink_to(victim)
    with pytest.raises(InstanceLockError, match="cannot take the lock"):
        InstanceLock([LockTarget(tmp_path / "x.lock", "x")]).acquire()
    assert victim.read_text() == "precious"


def test_run_directories_are_created_exclusively(tmp_path: Path) -> None:
    """Two runs started in the same second get two directories: <stamp> and <stamp>-2."""
    config = RecordConfig(directory=str(tmp_path / "logs"))
    now = datetime(2026, 12, 19, 20, 42, 39, tzinfo=UTC)
    first = claim_run_directory(config, now)
    second = claim_run_directory(config, now)
    assert first.name == "20261219-204239" and second.name == "20261219-204239-2"
    assert first.is_dir() and second.is_dir()


def test_the_recorder_never_deletes_a_file_it_did_not_create(tmp_path: Path) -> None:
    """A log file of the same name already exists (another writer's, live): the recorder fails
    to open it and says so, and the file is left as it was (not unlinked)."""
    config = RecordConfig(directory=str(tmp_path), per_run_directory=False)
    existing = tmp_path / "run-0001.mcap"
    existing.write_bytes(b"another daemon's live log")
    with pytest.raises(RecorderError, match="cannot open the first log file"):
        Recorder(config, rate_hz=120.0).open()
    assert existing.read_bytes() == b"another daemon's live log"
