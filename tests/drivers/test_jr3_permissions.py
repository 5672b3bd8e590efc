"""resource0 permissions as deployed: one group everywhere, and an unprivileged daemon that
lacks it gets an error that says what to install instead of a bare PermissionError.

Tests run as root, which bypasses file modes, so the opening happens in a child process dropped
to uid/gid 65534 (nobody) with no supplementary groups, or with exactly the group under test.
The group is ``irb6`` when this machine has it; otherwise an existing system group stands in and
the config names it (the code takes the group from ``drivers.jr3.pci.group``, never a literal),
so the test changes nothing on the machine.
"""

from __future__ import annotations

import grp
import json
import os
import re
import shutil
import subprocess
import sys
import sysconfig
import tempfile
from collections.abc import Callable, Iterator
from pathlib import Path

import pytest
import yaml

from irb6_hil.drivers.config import Jr3PciConfig
from irb6_hil.drivers.jr3 import layout
from tests.drivers.jr3_bench import FAKE_IDM

ROOT = Path(__file__).resolve().parents[2]
NOBODY = 65534
ADDRESS = "0000:03:00.0"

CHILD = """
import json, sys
from tests.drivers.fakes import config_with
from irb6_hil.drivers.jr3 import Jr3PciForceSensor
from irb6_hil.errors import DriverError
devices, firmware, group = sys.argv[1:4]
jr3 = {"firmware_path": firmware, "startup_timeout_s": 0.3, "offset_settle_s": 0,
       "poll_interval_s": 0.05, "pci": {"group": group}}
config = config_with({"force_sensor": "jr3", "actuator": "sim-daq", "jr3": jr3})
sensor = Jr3PciForceSensor(config.drivers, devices=__import__("pathlib").Path(devices))
try:
    sensor.open()
    print(json.dumps({"error": None}))
except DriverError as err:
    print(json.dumps({"error": str(err), "type": type(err).__name__}))
finally:
    sensor.close()
"""


def test_group_is_irb6_in_udev_rule_unit_deploy_doc_and_config() -> None:
    """The udev rule's chgrp, the unit's Group=, the group docs/deploy.md creates and puts resource0
    in, the config default and config/robot.yaml all name the same group."""
    rule = (ROOT / "drivers/jr3/90-jr3.rules").read_text()
    unit = (ROOT / "systemd/irb6-hil.service").read_text()
    deploy = (ROOT / "docs/deploy.md").read_text()
    robot = yaml.safe_load((ROOT / "config/robot.yaml").read_text())
    rule_groups = set(re.findall(r"/bin/chgrp (\S+) /sys%p/resource0", rule))
    unit_groups = set(re.findall(r"^Group=(\S+)$", unit, re.MULTILINE))
    created = set(re.findall(r"useradd --system --user-group .* (\S+)$", deploy, re.MULTILINE))
    listed = set(re.findall(r"resource0 +# group (\S+), mode 0660", deploy))
    groups = {
        "udev rule": rule_groups,
        "unit": unit_groups,
        "docs/deploy.md useradd": created,
        "docs/deploy.md ls -l": listed,
        "config default": {Jr3PciConfig().group},
        "robot.yaml": {robot["drivers"]["jr3"]["pci"]["group"]},
    }
    assert all(found == {"irb6"} for found in groups.values()), groups


def _stand_in_group() -> grp.struct_group:
    try:
        return grp.getgrnam("irb6")
    except KeyError:
        pass
    for name in ("adm", "daemon", "sys", "users", "staff"):
        try:
            group = grp.getgrnam(name)
        except KeyError:
            continue
        if group.gr_gid not in (0, NOBODY) and "nobody" not in group.gr_mem:
            return group
    pytest.skip("no group other than root and nogroup exists here to stand in for irb6")


@pytest.fixture
def sysfs() -> Iterator[Path]:
    """A fake sysfs device in a folder that nobody may enter (pytest's tmp_path is 0700)."""
    if os.geteuid() != 0:
        pytest.skip("needs root to create a file owned by another group and to drop to nobody")
    folder = Path(tempfile.mkdtemp(prefix="irb6-jr3-perm-"))
    try:
        folder.chmod(0o755)
        device = folder / "devices" / ADDRESS
        device.mkdir(parents=True)
        for part in (folder / "devices", device):
            part.chmod(0o755)
        (device / "vendor").write_text("0x1762\n")
        (device / "device").write_text("0x3111\n")
        (device / "resource0").write_bytes(bytes(layout.CHANNEL_BYTES))
        (folder / "fake.idm").write_bytes(FAKE_IDM)
        for path in (device / "vendor", device / "device", folder / "fake.idm"):
            path.chmod(0o644)
        yield folder
    finally:
        shutil.rmtree(folder)


def _dropper(groups: list[int]) -> Callable[[], None]:
    def drop() -> None:
        os.setgroups(groups)
        os.setgid(NOBODY)
        os.setuid(NOBODY)

    return drop


# The project's packages without the venv's interpreter, which may sit where nobody cannot go
# (a pyenv under /root): the venv's site-packages and src/ on the path of a system interpreter
# of the same version.
_PATH = os.pathsep.join([str(ROOT), str(ROOT / "src"), sysconfig.get_paths()["purelib"]])
_ENV = {"PATH": "/usr/bin:/bin", "PYTHONPATH": _PATH, "PYTHONDONTWRITEBYTECODE": "1"}


def _open_as_nobody(folder: Path, group: str, groups: list[int]) -> dict[str, str | None]:
    version = f"{sys.version_info.major}.{sys.version_info.minor}"
    candidates = (sys.executable, f"/usr/bin/python{version}", f"/usr/local/bin/python{version}")
    for python in candidates:
        try:
            result = subprocess.run(
                [python, "-c", CHILD, str(folder / "devices"), str(folder / "fake.idm"), group],
                preexec_fn=_dropper(groups),
                cwd=ROOT,
                env=_ENV,
                capture_output=True,
                text=True,
                timeout=120,
                check=False,
            )
        except OSError:  # not there, or nobody may not run it (a pyenv under /root)
            continue
        if "ModuleNotFoundError" not in result.stderr:
            break
    else:
        pytest.skip(
            f"no Python interpreter that user nobody may run imports the project: {candidates}"
        )
    assert result.returncode == 0, result.stderr
    answer: dict[str, str | None] = json.loads(result.stdout.strip().splitlines()[-1])
    return answer


@pytest.mark.slow
def test_without_the_udev_rule_the_error_says_install_it(sysfs: Path) -> None:
    """resource0 as the kernel leaves it (root:root 0600): the daemon's error says it is not
    readable and writable by the configured group and to install the udev rule."""
    group = _stand_in_group()
    resource = sysfs / "devices" / ADDRESS / "resource0"
    os.chown(resource, 0, 0)
    resource.chmod(0o600)
    answer = _open_as_nobody(sysfs, group.gr_name, [])
    error = answer["error"] or ""
    assert f"resource0 is not readable and writable by group {group.gr_name}" in error
    assert "install the udev rule drivers/jr3/90-jr3.rules" in error
    assert "PermissionError" not in error and "Errno" not in error


@pytest.mark.slow
def test_group_owned_resource_without_the_group_names_it(sysfs: Path) -> None:
    """resource0 as the udev rule leaves it (root:<group> 0660), opened by a process outside the
    group: the error names the group and says the daemon must run in it (Group=)."""
    group = _stand_in_group()
    resource = sysfs / "devices" / ADDRESS / "resource0"
    os.chown(resource, 0, group.gr_gid)
    resource.chmod(0o660)
    error = _open_as_nobody(sysfs, group.gr_name, [])["error"] or ""
    assert f"not in group {group.gr_name}" in error and f"Group={group.gr_name}" in error


@pytest.mark.slow
def test_with_the_group_the_open_gets_past_permissions(sysfs: Path) -> None:
    """The same file and process, now in the group: the mapping works and the firmware is
    written into it; start-up then stops at the first DSP step (no card behind the file)."""
    group = _stand_in_group()
    resource = sysfs / "devices" / ADDRESS / "resource0"
    os.chown(resource, 0, group.gr_gid)
    resource.chmod(0o660)
    error = _open_as_nobody(sysfs, group.gr_name, [group.gr_gid])["error"] or ""
    assert "'DSP running'" in error, error
    assert int.from_bytes(resource.read_bytes()[0:4], "little") == 0x0A1B  # program_lo[0]
