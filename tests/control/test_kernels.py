"""The compiled control kernels: plain Python gives the same results; compiled before cycle 1."""

from __future__ import annotations

import ctypes
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from irb6_hil import jit
from irb6_hil.composition import load_config
from irb6_hil.control import kernels
from irb6_hil.control.controller import AdaptiveImpedanceController, ControlSetpoint
from irb6_hil.task.runner import TaskRunner

REPO = Path(__file__).resolve().parents[2]
DT = 1.0 / 120.0
SIGNALS = ("xc", "xc_dot", "xr", "force", "e", "e_dot", "em", "q", "f", "kp", "kd")
FLAGS = ("contact", "engaged", "at_bound", "f_at_bound")


def scenario(cycles: int = 400) -> np.ndarray:
    """Free space, contact on z (and briefly x), a skipped slot, adaptation off, release, reset.

    Returns every output of every cycle, one row per cycle (flags as 0.0 / 1.0).
    """
    config = load_config(REPO / "config" / "paper-flat.yaml")
    controller = AdaptiveImpedanceController(config.controller, DT)
    controller.reset(np.array([0.6, 0.0, 0.01]))
    setpoint = ControlSetpoint()
    setpoint.force_setpoint[:] = (-10.0, 0.0, -40.0)
    rng = np.random.default_rng(11)
    rows = []
    for n in range(cycles):
        setpoint.force_axes[:] = (150 <= n < 250, False, 50 <= n < 330)
        setpoint.path_position[:] = (0.6, 1e-3 * n, 0.01 - 2e-5 * n)
        setpoint.path_velocity[:] = (0.0, 0.12, -2.4e-3)
        load = np.array([-8.0, 3.0, -45.0]) if n >= 60 else np.zeros(3)
        force = load * rng.uniform(0.0, 1.6, 3) + rng.normal(0.0, 1.0, 3)
        step = 2.0 * DT if n % 97 == 0 else DT
        out = controller.update(force, setpoint, step, adapt=n % 200 < 180)
        values = [getattr(out, name) for name in SIGNALS + FLAGS]
        rows.append(np.concatenate([np.asarray(v, dtype=np.float64) for v in values]))
        if n == 360:
            controller.reset(np.array([0.5, 0.1, 0.02]))
    return np.array(rows)


_CHILD = """
import ctypes, sys
import numpy as np
if sys.argv[2] == "mdwe":
    ctypes.CDLL(None).prctl(65, 1, 0, 0, 0)  # PR_SET_MDWE: no writable-then-executable memory
from irb6_hil import jit
from tests.control.test_kernels import scenario
np.save(sys.argv[1], scenario())
print(jit.JIT_AVAILABLE)
"""


def _mdwe_supported() -> bool:
    """Whether this kernel has PR_SET_MDWE (asked with PR_GET_MDWE, which changes nothing)."""
    return bool(ctypes.CDLL(None).prctl(66, 0, 0, 0, 0) >= 0)


@pytest.mark.skipif(not jit.JIT_AVAILABLE, reason=f"numba unavailable: {jit.UNAVAILABLE_REASON}")
def test_plain_python_kernels_give_the_compiled_results(tmp_path: Path) -> None:
    """Without numba (no executable memory as under MemoryDenyWriteExecute=yes, else
    NUMBA_DISABLE_JIT=1) the kernels run as Python and give the compiled outputs bit for bit."""
    mode = "mdwe" if _mdwe_supported() else "disable"
    env = dict(os.environ, PYTHONPATH=str(REPO))
    if mode == "disable":
        env["NUMBA_DISABLE_JIT"] = "1"
    path = tmp_path / "plain.npy"
    result = subprocess.run(
        [sys.executable, "-c", _CHILD, str(path), mode],
        capture_output=True, text=True, timeout=120, check=False, cwd=REPO, env=env,
    )  # fmt: skip
    assert result.returncode == 0, result.stderr[-3000:]
    if mode == "mdwe":
        assert result.stdout.strip() == "False"  # numba could not load: the fallback ran
    plain = np.load(path)
    compiled = scenario()
    engaged = 3 * len(SIGNALS) + 3 * FLAGS.index("engaged")
    at_bound = 3 * len(SIGNALS) + 3 * FLAGS.index("at_bound")
    assert compiled[:, engaged].any() and compiled[:, engaged + 2].any()  # x and z engage
    assert compiled[:, at_bound : at_bound + 3].any()  # and a projection bound is active
    assert np.array_equal(plain, compiled)


@pytest.mark.skipif(not jit.JIT_AVAILABLE, reason=f"numba unavailable: {jit.UNAVAILABLE_REASON}")
def test_construction_compiles_what_the_loop_calls(config_dir: Path) -> None:
    """After construction, cycles fed by the task runner add no kernel variant (no compile on the
    loop thread), also after a skipped slot and with adaptation off."""
    config = load_config(config_dir / "paper-flat.yaml")
    controller = AdaptiveImpedanceController(config.controller, DT)
    compiled = len(kernels.controller_step.signatures)
    assert compiled >= 1
    task = TaskRunner(config.task)
    start = np.asarray(config.task.start_position_m, dtype=np.float64)
    controller.reset(start)
    task.start(0.0, start)
    for n in range(5):
        setpoint = task.update(n * DT, controller.out.engaged, controller.out.xc)
        controller.update(np.array([0.0, 0.0, -1.0]), setpoint, DT * (1 + n % 2), adapt=n < 3)
    assert len(kernels.controller_step.signatures) == compiled


@pytest.mark.skipif(not jit.JIT_AVAILABLE, reason=f"numba unavailable: {jit.UNAVAILABLE_REASON}")
def test_a_kernel_without_a_cache_location_is_compiled_uncached() -> None:
    """A function numba cannot cache (source not in a file, like a read-only install without
    NUMBA_CACHE_DIR) is still compiled, not refused at import."""
    namespace: dict[str, object] = {}
    exec("def twice(x):\n    return 2.0 * x\n", namespace)
    kernel = jit.njit(namespace["twice"])
    assert kernel(1.5) == 3.0
    assert len(kernel.signatures) == 1  # a numba dispatcher, not the plain function
