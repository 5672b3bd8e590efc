"""`make lint` refuses an import that points up the layers (import-linter's layers contract).

The contract lives in pyproject.toml ([tool.importlinter]); `make lint` runs it. Each test here
copies the package and the contract into a temporary folder, adds one upward import to the copy
and runs the same command there: the unchanged copy keeps the contract (so what fails is the
added import), the changed one is refused with the offending import named.
"""

from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
LINT_IMPORTS = Path(sys.executable).parent / "lint-imports"
COMMAND = "lint-imports --no-logo pyproject.toml"


def _copy(tmp_path: Path) -> Path:
    shutil.copytree(REPO / "src" / "irb6_hil", tmp_path / "src" / "irb6_hil",
                    ignore=shutil.ignore_patterns("__pycache__"))  # fmt: skip
    shutil.copy(REPO / "pyproject.toml", tmp_path / "pyproject.toml")
    return tmp_path


def _lint(root: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "PYTHONPATH": str(root / "src")}
    return subprocess.run(
        [str(LINT_IMPORTS), "--no-logo", "--no-cache", "pyproject.toml"],
        cwd=root, env=env, capture_output=True, text=True, timeout=120, check=False,
    )  # fmt: skip


def test_make_lint_runs_the_layers_contract() -> None:
    """The lint target runs import-linter on the contract in pyproject.toml, which names the
    layers from the commands and the composed configuration down to errors, and ignores no
    import."""
    makefile = (REPO / "Makefile").read_text()
    target = re.search(r"^lint:.*?(?=^\S)", makefile, flags=re.M | re.S)
    assert target is not None and COMMAND in target.group(0)
    pyproject = (REPO / "pyproject.toml").read_text()
    assert "ignored_imports" not in pyproject
    assert 'type = "layers"' in pyproject and '"cli : commands : composition"' in pyproject


@pytest.mark.parametrize(
    ("module", "line", "refusal"),
    [
        # the domain reaching up into the runtime
        ("robot/kinematics.py", "import irb6_hil.runtime.cycle",
         "irb6_hil.robot is not allowed to import irb6_hil.runtime"),
        # safety reaching up to a driver, inside a function (still an import that runs)
        ("safety/limits.py", "def _late() -> None:\n    import irb6_hil.drivers.base",
         "irb6_hil.safety is not allowed to import irb6_hil.drivers"),
        # two packages of one layer that must stay independent
        ("record/signals.py", "import irb6_hil.drivers.base",
         "irb6_hil.record is not allowed to import irb6_hil.drivers"),
    ],
)  # fmt: skip
def test_lint_refuses_an_upward_import(
    tmp_path: Path, module: str, line: str, refusal: str
) -> None:
    """The unchanged copy keeps the contract; with ``line`` added to ``module`` lint exits 1
    and names the layer that may not import the other, and the added import."""
    root = _copy(tmp_path)
    kept = _lint(root)
    assert kept.returncode == 0, kept.stdout[-3000:] + kept.stderr[-3000:]
    assert "Layers only point down KEPT" in kept.stdout
    path = root / "src" / "irb6_hil" / module
    path.write_text(path.read_text() + "\n\n" + line + "\n")
    refused = _lint(root)
    assert refused.returncode == 1, refused.stdout[-3000:]
    assert "Layers only point down BROKEN" in refused.stdout
    assert refusal in refused.stdout, refused.stdout[-3000:]
    dotted = "irb6_hil." + module.removesuffix(".py").replace("/", ".")
    assert dotted in refused.stdout


def test_lint_refuses_the_whole_config_below_the_top(tmp_path: Path) -> None:
    """A package below the top importing Irb6Config (composition.schema, which composes every
    section) is an upward import the layers contract refuses, at run time and under
    TYPE_CHECKING alike: a package below names the sections it reads in its own protocol."""
    root = _copy(tmp_path)
    path = root / "src" / "irb6_hil" / "runtime" / "offline.py"
    original = path.read_text()
    typing_only = (
        "from typing import TYPE_CHECKING\n"
        "if TYPE_CHECKING:\n    import irb6_hil.composition.schema\n"
    )
    path.write_text(original + "\n\n" + typing_only)
    typed = _lint(root)
    assert typed.returncode == 1, typed.stdout[-3000:]
    assert "irb6_hil.runtime.offline -> irb6_hil.composition.schema" in typed.stdout
    path.write_text(original + "\n\nimport irb6_hil.composition.schema\n")
    refused = _lint(root)
    assert refused.returncode == 1, refused.stdout[-3000:]
    assert "Layers only point down BROKEN" in refused.stdout
    assert "irb6_hil.runtime is not allowed to import irb6_hil.composition" in refused.stdout
    assert "irb6_hil.runtime.offline -> irb6_hil.composition.schema" in refused.stdout
