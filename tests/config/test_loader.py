"""Configuration loading: strict validation with errors that name the key path and the file."""

from __future__ import annotations

from pathlib import Path

import pytest

from irb6_hil.cli import main
from irb6_hil.composition import load_config
from irb6_hil.errors import ConfigError, StabilityError


def _write(tmp_path: Path, config_dir: Path, replace: tuple[str, str] | None = None) -> Path:
    text = (config_dir / "paper-flat.yaml").read_text()
    if replace is not None:
        assert replace[0] in text
        text = text.replace(*replace)
    path = tmp_path / "case.yaml"
    path.write_text(text)
    return path


@pytest.mark.parametrize("name", ["paper-flat.yaml", "paper-incline.yaml", "robust.yaml"])
def test_shipped_configs_load(config_dir: Path, name: str) -> None:
    """Every shipped experiment config validates and passes the stability checks."""
    config = load_config(config_dir / name)
    assert config.controller.adaptation.f_sign == "derived"


def test_unknown_key_names_path_and_file(tmp_path: Path, config_dir: Path) -> None:
    """An unknown key is an error that names its full key path and the file."""
    path = _write(tmp_path, config_dir, ("    zeta: 1.0", "    zeta: 1.0\n    zetta: 2.0"))
    with pytest.raises(ConfigError) as info:
        load_config(path)
    message = str(info.value)
    assert "controller.reference_model.zetta" in message
    assert "unknown key" in message
    assert str(path) in message


def test_wrong_type_is_an_error(tmp_path: Path, config_dir: Path) -> None:
    """A string where a number belongs is refused, not coerced."""
    path = _write(tmp_path, config_dir, ("    zeta: 1.0", '    zeta: "1.0"'))
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert "controller.reference_model.zeta" in str(info.value)
    assert "'1.0'" in str(info.value)


def test_out_of_range_is_an_error(tmp_path: Path, config_dir: Path) -> None:
    """A negative damping ratio is out of range and named."""
    with pytest.raises(ConfigError) as info:
        load_config(config_dir / "paper-flat.yaml", ["controller.reference_model.zeta=-1"])
    assert "controller.reference_model.zeta" in str(info.value)


def test_exponent_without_sign_reads_as_float(config_dir: Path) -> None:
    """1.0e5 (YAML 1.1 would make it a string) is read as a number."""
    config = load_config(
        config_dir / "paper-flat.yaml", ["plant.environment.stiffness_n_per_m=1.0e5"]
    )
    assert config.plant.environment.stiffness_n_per_m == 1e5


def test_override_is_validated(config_dir: Path) -> None:
    """--set values go through the same validation as the file."""
    with pytest.raises(ConfigError) as info:
        load_config(config_dir / "paper-flat.yaml", ["plant.servo.tau_s=fast"])
    assert "plant.servo.tau_s" in str(info.value)
    with pytest.raises(ConfigError):
        load_config(config_dir / "paper-flat.yaml", ["no-equals-sign"])


def test_eq21_violation_refused(config_dir: Path) -> None:
    """wp >= 2 zeta omega violates eq (21) and the error names that condition."""
    with pytest.raises(StabilityError) as info:
        load_config(config_dir / "paper-flat.yaml", ["controller.adaptation.wp_per_s=12.0"])
    assert "eq (21)" in str(info.value)


def test_unstable_closed_loop_refused(config_dir: Path) -> None:
    """Too little damping for the stiffest surface in range is refused as unstable."""
    with pytest.raises(StabilityError) as info:
        load_config(
            config_dir / "paper-flat.yaml",
            ["stability.env_stiffness_max_n_per_m=1.0e6"],
        )
    assert "closed loop unstable" in str(info.value)
    assert "kE" in str(info.value)


def test_check_config_exit_codes(config_dir: Path, capsys: pytest.CaptureFixture[str]) -> None:
    """check-config exits 0 on a good config, 1 naming the failed condition otherwise."""
    assert main(["check-config", str(config_dir / "paper-flat.yaml")]) == 0
    out = capsys.readouterr().out
    assert "slowest mode" in out and "margin" in out
    assert (
        main(
            [
                "check-config",
                str(config_dir / "paper-flat.yaml"),
                "--set",
                "controller.adaptation.wp_per_s=12.0",
            ]
        )
        == 1
    )
    assert "eq (21)" in capsys.readouterr().err
    assert main(["check-config", str(config_dir / "missing.yaml")]) == 1


def test_check_config_takes_config_like_every_command(
    config_dir: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """`check-config --config FILE` works as `check-config FILE`; neither or both is a usage
    error that says so."""
    assert main(["check-config", "--config", str(config_dir / "paper-flat.yaml")]) == 0
    assert capsys.readouterr().out.rstrip().endswith("paper-flat.yaml: ok")
    for argv in (["check-config"], ["check-config", "a.yaml", "--config", "b.yaml"]):
        with pytest.raises(SystemExit) as exit_info:
            main(argv)
        assert exit_info.value.code == 2
        assert "give the configuration file once" in capsys.readouterr().err


def test_extends_merges_and_overrides(tmp_path: Path, config_dir: Path) -> None:
    """A file that extends another takes its values and overrides only what it names."""
    child = tmp_path / "child.yaml"
    child.write_text(
        f"extends: {config_dir / 'paper-flat.yaml'}\nplant:\n  environment:\n    friction_mu: 0.5\n"
    )
    config = load_config(child)
    base = load_config(config_dir / "paper-flat.yaml")
    assert config.plant.environment.friction_mu == 0.5
    assert config.plant.environment.stiffness_n_per_m == base.plant.environment.stiffness_n_per_m
    assert config.controller == base.controller


def test_extends_errors_name_both_files(tmp_path: Path, config_dir: Path) -> None:
    """An error in a merged config names the file and the one it extends; cycles are refused."""
    child = tmp_path / "child.yaml"
    child.write_text(f"extends: {config_dir / 'paper-flat.yaml'}\nplant:\n  sead: 3\n")
    with pytest.raises(ConfigError) as info:
        load_config(child)
    assert "plant.sead" in str(info.value) and "paper-flat.yaml" in str(info.value)
    loop = tmp_path / "loop.yaml"
    loop.write_text("extends: loop.yaml\n")
    with pytest.raises(ConfigError, match="levels"):
        load_config(loop)
