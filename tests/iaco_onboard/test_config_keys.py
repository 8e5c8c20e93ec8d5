"""The accepted config keys: each has a meaning and a unit, ``iaco-onboard --print-config``
lists exactly them, and there are few of them."""

import re

import pytest

from iaco_onboard import cli
from iaco_onboard.config import ConfigError, config_keys, toml_value, unit_of
from iaco_onboard.onboard_config import OnboardConfig
from iaco_onboard.vehicle import VehicleParams

KEYS = config_keys(OnboardConfig)
TABLES = sorted({k.name.split(".")[0] for k in KEYS})
#: [executive] (issue 25: its own rework) is counted apart from the rest.
EXECUTIVE = "executive"


def _printed(capsys, *argv) -> dict[str, str]:
    assert cli.main(["--print-config", *argv]) == 0
    lines = [ln for ln in capsys.readouterr().out.splitlines() if ln and not ln.startswith("#")]
    return dict(re.match(r"(\S+) = (.*?)\s+\[", ln).groups() for ln in lines)


def test_every_key_outside_the_executive_has_a_meaning():
    missing = [k.name for k in KEYS if not k.meaning and not k.name.startswith(EXECUTIVE + ".")]
    assert not missing


def test_every_executive_key_has_a_meaning():
    assert all(k.meaning for k in KEYS if k.name.startswith(EXECUTIVE + "."))


def test_units_come_from_the_key_names():
    assert [unit_of(n) for n in ("max_speed_m_s", "decel_m_s2", "yaw_rate_rad_s", "mount_yaw_rad", "rate_hz",
                                 "timeout_s", "margin_m", "ants", "steering")] == \
        ["m/s", "m/s^2", "rad/s", "rad", "Hz", "s", "m", "-", "-"]


def test_print_config_lists_exactly_the_keys_the_loader_accepts(capsys, tmp_path):
    printed = _printed(capsys)
    assert list(printed) == [k.name for k in KEYS]
    # every listed key loads (at its default) ...
    lines = []
    for table in TABLES + ["planning.iaco"]:
        lines.append(f"[{table}]")
        lines += [f"{k.name[len(table) + 1:]} = {toml_value(k.value)}" for k in KEYS
                  if k.name.rsplit(".", 1)[0] == table]
    full = tmp_path / "full.toml"
    full.write_text("\n".join(lines) + "\n")
    assert OnboardConfig.load(full) == OnboardConfig()
    # ... and the loader knows no key it does not list
    for table in TABLES + ["planning.iaco"]:
        bad = tmp_path / "bad.toml"
        bad.write_text(f"[{table}]\nno_such_key = 1\n")
        with pytest.raises(ConfigError, match="no_such_key") as err:
            OnboardConfig.load(bad)
        known = re.search(r"known: (.*)\)", str(err.value)).group(1).split(", ")
        listed = {k.name[len(table) + 1:].split(".")[0] for k in KEYS if k.name.startswith(table + ".")}
        assert set(known) == listed, table


def test_print_config_with_a_file_prints_its_effective_values(capsys, tmp_path):
    cfg = tmp_path / "onboard.toml"
    cfg.write_text("[vehicle]\nmax_speed_m_s = 0.7\n[planning.iaco]\nants = 12\n")
    printed = _printed(capsys, "--config", str(cfg))
    assert printed["vehicle.max_speed_m_s"] == "0.7" and printed["planning.iaco.ants"] == "12"
    assert printed["vehicle.max_yaw_rate_rad_s"] == toml_value(VehicleParams().max_yaw_rate_rad_s)
    cfg.write_text("[vehicle]\nmax_speed_mps = 0.7\n")
    assert cli.main(["--print-config", "--config", str(cfg)]) == 2
    assert "max_speed_mps" in capsys.readouterr().err


def test_no_layer_keeps_a_copy_of_the_vehicle_model():
    vehicle = {k.name.split(".", 1)[1] for k in KEYS if k.name.startswith("vehicle.")}
    for table in ("follower", "safety", "evasion"):
        assert not {k.name.split(".", 1)[1] for k in KEYS if k.name.startswith(table + ".")} & vehicle, table


def test_few_keys_outside_the_executive():
    mine = [k for k in KEYS if not k.name.startswith(EXECUTIVE + ".")]
    assert len(mine) <= 64, len(mine)


def test_at_most_80_keys_in_all():
    assert len(KEYS) <= 80, len(KEYS)
