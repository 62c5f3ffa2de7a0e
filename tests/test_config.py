import dataclasses
import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from estimator_rt.config import Config, VehicleConfig, config_as_dict, load_config
from estimator_rt.errors import ConfigError

ROOT = Path(__file__).resolve().parent.parent
DEFAULT = ROOT / "config" / "default.yaml"


def write(tmp_path: Path, text: str, name: str = "c.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


def test_default_config_loads_with_evoque():
    cfg = load_config(DEFAULT)
    assert cfg.vehicle.name == "Range Rover Evoque"
    assert cfg.vehicle.mass_kg == 2290.0 and cfg.vehicle.a1_m == 1.365
    assert cfg.vehicle.pacejka_lateral.B == pytest.approx(9.81376)
    assert cfg.dbc[0].name == "estimator_rt.dbc" and cfg.dbc[0].is_file()
    assert "yaw_rate" in cfg.signals and cfg.sideslip.particles == 10


def test_default_yaml_spells_out_every_dataclass_default():
    """config/default.yaml is the documentation of the defaults: it must equal them."""
    raw = yaml.safe_load(DEFAULT.read_text())
    defaults = config_as_dict(Config())
    for section in ("bus", "loop", "sideslip", "friction", "outputs", "realtime", "checks"):
        assert raw[section] == defaults[section], section
    evoque = yaml.safe_load((ROOT / "config" / "vehicles" / "evoque.yaml").read_text())
    assert evoque == config_as_dict(VehicleConfig())


def test_frozen():
    cfg = load_config(DEFAULT)
    with pytest.raises(dataclasses.FrozenInstanceError):
        cfg.sideslip.particles = 3


@pytest.mark.parametrize(
    ("text", "key", "why"),
    [
        ("sideslip: {particle: 10}", "sideslip.particle", "unknown key"),
        ("sideslip: {particles: ten}", "sideslip.particles", "expected an integer"),
        ("sideslip: {particles: 0}", "sideslip.particles", "must be ≥ 1"),
        ("sideslip: {resampling: best}", "sideslip.resampling", "must be one of"),
        ("friction: {mu_min: 1.5}", "friction.mu_min", "must be below"),
        ("friction: {excitation_hold: 2.5}", "friction.excitation_hold", "must be at most"),
        ("loop: {period_s: .nan}", "loop.period_s", "must be finite"),
        ("bus: {fd: 1}", "bus.fd", "expected true or false"),
        ("dbc: [missing.dbc]", "dbc[0]", "no such file"),
        ("signals: {yaw: {message: A, signal: B}}\ndbc: []", "signals.yaw", "unknown input slot"),
        ("signals: {yaw_rate: {message: A}}", "signals.yaw_rate.signal", "missing"),
        ("vehicle: {mass_kg: -3}", "vehicle.mass_kg", "must be >"),
        ("topsecret: 1", "topsecret", "unknown key"),
    ],
)
def test_bad_values_name_file_and_key(tmp_path, text, key, why):
    path = write(tmp_path, text)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.key == key
    assert why in info.value.why
    assert str(path) in str(info.value)


def test_error_in_vehicle_file_names_that_file(tmp_path):
    v = write(tmp_path, "mass_kg: 1500\nwheelbase: 2.7\n", "car.yaml")
    c = write(tmp_path, "vehicle: car.yaml\n")
    with pytest.raises(ConfigError) as info:
        load_config(c)
    assert info.value.file == str(v) and info.value.key == "wheelbase"


def test_not_yaml_and_missing_file(tmp_path):
    with pytest.raises(ConfigError, match="not valid YAML at line 1"):
        load_config(write(tmp_path, "sideslip: {particles: [1,"))
    with pytest.raises(ConfigError, match="cannot read"):
        load_config(tmp_path / "nope.yaml")


def test_partial_config_takes_defaults(tmp_path):
    cfg = load_config(write(tmp_path, "sideslip: {particles: 100}\n"))
    assert cfg.sideslip.particles == 100 and cfg.sideslip.weight_r == Config().sideslip.weight_r
    assert cfg.vehicle == VehicleConfig()


def test_numba_cache_dir_is_relative_to_the_config_file(tmp_path, monkeypatch):
    """It was taken relative to the working directory, which is / under systemd."""
    monkeypatch.chdir(ROOT)
    sub = tmp_path / "etc"
    sub.mkdir()
    cfg = load_config(write(sub, "realtime: {numba_cache_dir: cache/numba}\n"))
    assert cfg.realtime.numba_cache_dir == str(sub.resolve() / "cache" / "numba")
    cfg = load_config(write(sub, "realtime: {numba_cache_dir: /var/cache/x}\n"))
    assert cfg.realtime.numba_cache_dir == "/var/cache/x"
    with pytest.raises(ConfigError, match="realtime.numba_cache_dir: must not be empty"):
        load_config(write(sub, "realtime: {numba_cache_dir: ''}\n"))  # would be the config's folder


def test_cli_bad_config_is_one_line_and_exit_2(tmp_path):
    path = write(tmp_path, "sideslip: {particles: -1}\n")
    proc = subprocess.run([sys.executable, "-m", "estimator_rt.cli", "check-config", str(path)],
                          capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2
    lines = proc.stderr.strip().splitlines()
    assert len(lines) == 1 and "sideslip.particles" in lines[0] and str(path) in lines[0]
    assert "Traceback" not in proc.stderr


def test_roll_gradient_matches_roll_equilibrium():
    v = VehicleConfig()
    a_y = 5.0
    phi = v.roll_gradient_rad_per_m_s2 * a_y
    arm = v.cg_height_m - v.roll_axis_height_m
    k = v.roll_stiffness_front_n_m_rad + v.roll_stiffness_rear_n_m_rad
    # moment balance about the roll axis: K φ = m (h−d) (a_y + g φ)
    assert k * phi == pytest.approx(v.mass_kg * arm * (a_y + 9.80665 * phi))
