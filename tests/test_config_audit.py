"""Bad config files and CLI arguments: each is one line naming the file (and key), a non-zero exit.

The cases come from an audit that ran every key of config/default.yaml through bad values (NaN,
inf, wrong types, out of range) and the CLI through bad files; these are the ones that gave a
traceback, exit 0, or a message without the key or the right file.
"""

import logging
from pathlib import Path

import numpy as np
import pytest

from estimator_rt.cli import main
from estimator_rt.config import load_config
from estimator_rt.errors import CodecError, ConfigError
from estimator_rt.io.dbc import load_dbc
from estimator_rt.report import ESTIMATE_COLUMNS, TRUTH_COLUMNS

ROOT = Path(__file__).resolve().parent.parent
DBC = ROOT / "dbc" / "estimator_rt.dbc"
EVOQUE = (ROOT / "config" / "vehicles" / "evoque.yaml").read_text()
YAW = "yaw_rate: {message: IMU_Data, signal: YawRate"


@pytest.mark.parametrize(
    ("text", "key", "why"),
    [
        ("sideslip:\n  particles: 10\n  particles: 0\n", "sideslip.particles",
         "given twice, at lines 2 and 3"),
        ("sideslip: {particles: 5}\nsideslip: {seed: 3}\n", "sideslip", "given twice"),
        (f"dbc: [{DBC}]\nsignals:\n  {YAW}}}\n  {YAW}, factor: 2}}\n", "signals.yaw_rate", "given twice"),
        ("vehicle: nope.yaml\n", "vehicle", "no such file"),
        ("vehicle: .\n", "vehicle", "not a file"),
        ("vehicle: {a1_m: 3.0}\n", "vehicle.a1_m", "must be below wheelbase_m"),
        ("vehicle: {roll_stiffness_front_n_m_rad: 1000.0, roll_stiffness_rear_n_m_rad: 1000.0}\n",
         "vehicle.roll_stiffness_front_n_m_rad", "no roll equilibrium"),
        ("vehicle: {cg_height_m: 10.0}\n", "vehicle.roll_stiffness_front_n_m_rad", "no roll equilibrium"),
        ("vehicle: {pacejka_lateral: {a1: -0.001}}\n", "vehicle.pacejka_lateral.a1", "peak friction"),
        ("sideslip: {seed: 18446744073709551616}\n", "sideslip.seed", "must be ≤"),
        ("friction: {seed: 100000000000000000000000}\n", "friction.seed", "must be ≤"),
        (f"dbc: [{DBC}]\nsignals:\n  {YAW}, factor: 0}}\n", "signals.yaw_rate.factor", "must not be 0"),
        ("sideslip: {baselines: {ukf_alpha: 1.0e-9}}\n", "sideslip.baselines.ukf_alpha", "must be ≥"),
    ],
    ids=["dup-key", "dup-section", "dup-signal", "vehicle-missing", "vehicle-dir", "a1-inline",
         "roll-stiffness", "roll-cg", "pacejka-a1", "seed-2^64", "friction-seed", "factor-0", "ukf-alpha"],
)
def test_bad_config_names_key_and_file(tmp_path, text, key, why):
    path = tmp_path / "c.yaml"
    path.write_text(text, encoding="utf-8")
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert (info.value.key, info.value.file) == (key, str(path))
    assert why in info.value.why


@pytest.mark.parametrize(
    ("data", "why"),
    [
        ("vehicle: {name: Citro\xebn}\n".encode("latin-1"), "not UTF-8 text"),
        ("sideslip: {particles: 5}\n".encode("utf-16"), "not UTF-8 text"),
        (b"\x89PNG\r\n\x1a\n\x00\x00\x00\rIHDR\xff\xfe", "not UTF-8 text"),
        (b"sideslip: {particles: [1,\n", "expected the node content"),
        (b"vehicle: {name: a\x00b}\n", "special characters are not allowed"),
    ],
    ids=["latin-1", "utf-16", "binary", "yaml-problem", "nul"],
)
def test_unreadable_config_is_a_config_error(tmp_path, data, why):
    path = tmp_path / "c.yaml"
    path.write_bytes(data)
    with pytest.raises(ConfigError) as info:
        load_config(path)
    assert info.value.file == str(path) and why in info.value.why


def test_error_in_vehicle_file_names_that_file_and_its_key(tmp_path):
    car = tmp_path / "car.yaml"
    car.write_text(EVOQUE.replace("a1_m: 1.365", "a1_m: 2.665"), encoding="utf-8")
    (tmp_path / "c.yaml").write_text("vehicle: car.yaml\n")
    with pytest.raises(ConfigError) as info:
        load_config(tmp_path / "c.yaml")
    assert (info.value.file, info.value.key) == (str(car), "a1_m")


def test_yaml_1_2_exponent_is_a_number(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("loop: {period_s: 4e-3}\nfriction: {force_noise_n: 4E+2}\n")
    cfg = load_config(path)
    assert cfg.loop.period_s == 0.004 and cfg.friction.force_noise_n == 400.0


def test_merge_key_override_is_not_a_duplicate(tmp_path):
    path = tmp_path / "c.yaml"
    path.write_text("sideslip: &s {particles: 5, seed: 3}\nfriction: {<<: *s, particles: 7}\n")
    cfg = load_config(path)
    assert (cfg.friction.particles, cfg.friction.seed) == (7, 3)


def test_binary_dbc_message_is_one_short_line(tmp_path):
    path = tmp_path / "junk.dbc"
    path.write_bytes(bytes(range(256)) * 8)
    with pytest.raises(CodecError) as info:
        load_dbc(path)
    text = str(info.value)
    assert str(path) in text and len(text) < len(str(path)) + 250 and text.isprintable()


def test_a_bad_dbc_is_named_with_its_config_file_and_key(tmp_path, capsys):
    junk = tmp_path / "junk.dbc"
    junk.write_text("this is not a DBC\n")
    cfg = tmp_path / "c.yaml"
    cfg.write_text(f"dbc: [{DBC}, {junk}]\n")
    rc, err = _cli(capsys, "check-config", str(cfg))
    line = err.strip()
    assert rc == 2 and len(line.splitlines()) == 1
    assert line.count(str(cfg)) == 1 and "dbc[1]" in line and str(junk) in line


def test_a_cycle_key_unlike_the_dbc_cycle_is_a_warning_naming_both(caplog):
    import dataclasses

    from estimator_rt.io.codec import InputDecoder

    cfg = load_config(ROOT / "config" / "default.yaml")
    with caplog.at_level(logging.WARNING, logger="estimator_rt.io.codec"):
        InputDecoder(cfg)
        assert not caplog.records  # the reference DBC's cycles are the defaults
        longer = dataclasses.replace(cfg.friction, wheel_speed_period_s=0.02)  # only less sensitive
        InputDecoder(dataclasses.replace(cfg, friction=longer))
        assert not caplog.records
        shorter = dataclasses.replace(cfg.sideslip, steering_period_s=0.005)
        InputDecoder(dataclasses.replace(cfg, sideslip=shorter))
    (line,) = [r.getMessage() for r in caplog.records if r.name == "estimator_rt.io.codec"]
    assert line.startswith(str(cfg.source)) and "sideslip.steering_period_s is 0.005 s" in line
    assert "SteeringAngle (0xC2) 10 ms; set it to at least 0.01 s" in line


def _csv(path: Path, columns, rows: int = 3) -> Path:
    t = np.arange(rows) * 0.01
    table = np.column_stack([t] + [np.zeros(rows)] * (len(columns) - 1))
    np.savetxt(path, table, delimiter=",", header=",".join(columns), comments="")
    return path


def _cli(capsys, *argv):
    rc = main(list(argv))
    err = capsys.readouterr().err
    return rc, err


@pytest.mark.parametrize("drop", ["t_s", "beta_rad", "mu_max_rl"])
def test_evaluate_names_the_file_missing_a_column(tmp_path, capsys, drop):
    est = _csv(tmp_path / "est.csv", ESTIMATE_COLUMNS)
    truth = _csv(tmp_path / "truth.csv", [c for c in TRUTH_COLUMNS if c != drop] + ["x_m"])
    rc, err = _cli(capsys, "evaluate", "--estimates", str(est), "--truth", str(truth))
    assert rc == 1 and str(truth) in err and drop in err and len(err.strip().splitlines()) == 1


@pytest.mark.parametrize("t_s", [[0.0, np.nan, 0.02], [0.0, 0.02, 0.01]], ids=["nan", "backwards"])
def test_evaluate_refuses_a_truth_time_base_that_is_not_one(tmp_path, capsys, t_s):
    est = _csv(tmp_path / "est.csv", ESTIMATE_COLUMNS)
    truth = _csv(tmp_path / "truth.csv", TRUTH_COLUMNS)
    table = np.loadtxt(truth, delimiter=",", skiprows=1)
    table[:, 0] = t_s
    np.savetxt(truth, table, delimiter=",", header=",".join(TRUTH_COLUMNS), comments="")
    rc, err = _cli(capsys, "evaluate", "--estimates", str(est), "--truth", str(truth))
    assert rc == 1 and str(truth) in err and "t_s is not finite and non-decreasing" in err


def test_evaluate_reads_an_estimates_csv_without_state_and_bounds(tmp_path, capsys):
    est = _csv(tmp_path / "est.csv", ESTIMATE_COLUMNS)
    truth = _csv(tmp_path / "truth.csv", TRUTH_COLUMNS)
    assert _cli(capsys, "evaluate", "--estimates", str(est), "--truth", str(truth)) == (0, "")


def test_evaluate_says_what_it_reads_and_writes(tmp_path, capsys, caplog):
    """A helper's audit: a header-only CSV leaked numpy's UserWarning, a truth of another drive
    was used over the overlap without a word, and --plot p wrote p.png while saying p."""
    est = _csv(tmp_path / "est.csv", ESTIMATE_COLUMNS)
    empty = tmp_path / "empty.csv"
    empty.write_text(",".join(ESTIMATE_COLUMNS) + "\n")
    rc, err = _cli(capsys, "evaluate", "--estimates", str(empty), "--truth", str(est))
    assert rc == 1 and err.strip() == f"estimator-rt: {empty}: no rows below its header"
    short = _csv(tmp_path / "truth.csv", TRUTH_COLUMNS, rows=10)
    long = _csv(tmp_path / "long.csv", ESTIMATE_COLUMNS, rows=100)
    with caplog.at_level("WARNING", logger="estimator_rt.report"):
        assert _cli(capsys, "evaluate", "--estimates", str(long), "--truth", str(short))[0] == 0
    assert any("overlap over" in r.getMessage() for r in caplog.records)
    pytest.importorskip("matplotlib")
    truth = _csv(tmp_path / "truth_full.csv", TRUTH_COLUMNS)
    plot = str(tmp_path / "p")
    assert main(["evaluate", "--estimates", str(est), "--truth", str(truth), "--plot", plot]) == 0
    assert capsys.readouterr().out.strip().endswith(f"plot: {tmp_path / 'p.png'}")
    assert (tmp_path / "p.png").is_file()


def test_evaluate_estimates_without_outputs(tmp_path, capsys):
    truth = _csv(tmp_path / "truth.csv", TRUTH_COLUMNS)
    rc, err = _cli(capsys, "evaluate", "--estimates", str(truth), "--truth", str(truth))
    assert rc == 1 and "missing column(s)" in err and str(truth) in err


@pytest.mark.parametrize(
    "argv",
    [["bench", "decode", "--steps", "0"], ["bench", "filters", "--steps", "-5"],
     ["simulate", "straight", "--out", "x", "--seed", "-1"], ["demo", "--seed", "-2"]],
    ids=["steps-0", "steps-neg", "seed-neg", "demo-seed-neg"],
)
def test_bad_count_argument_is_a_usage_error(capsys, argv):
    with pytest.raises(SystemExit) as info:
        main(argv)
    err = capsys.readouterr().err
    assert info.value.code == 2 and "expected an integer ≥" in err and "Traceback" not in err


@pytest.mark.parametrize("cmd", ["simulate", "bench"])
def test_out_that_is_a_file_is_one_line(tmp_path, capsys, cmd):
    blocker = tmp_path / "a_file"
    blocker.write_text("x")
    argv = ["simulate", "straight"] if cmd == "simulate" else ["bench", "decode", "--steps", "10"]
    rc, err = _cli(capsys, *argv, "--out", str(blocker))
    # an argument error (exit 2), said before any work; it was errno 17's "File exists", exit 1
    assert rc == 2 and err.strip() == f"estimator-rt: --out {blocker}: exists and is not a directory"


def test_a_config_that_maps_no_input_is_refused(tmp_path, capsys):
    """A helper's audit: a config naming only what it changes got no signal map (dbc: and signals:
    have no default), and with a DBC alone check-config said ok and offline replayed every frame
    unused, every output invalid."""
    for text in ("sideslip: {particles: 20}\n", f"dbc: [{DBC}]\n"):
        cfg = tmp_path / "c.yaml"
        cfg.write_text(text)
        rc, err = _cli(capsys, "check-config", str(cfg))
        assert rc == 2 and err.strip().startswith(f"estimator-rt: {cfg}: signals: no input is mapped")


def test_demo_refuses_an_unknown_manoeuvre_before_any_work(tmp_path, capsys):
    rc, err = _cli(capsys, "demo", "--out", str(tmp_path), "--manoeuvres", "straight", "nosuch")
    assert rc == 2 and "unknown manoeuvre 'nosuch'" in err and not any(tmp_path.iterdir())


def test_demo_without_matplotlib_is_one_line_before_any_work(tmp_path, capsys, monkeypatch):
    """A helper's audit: demo without matplotlib ran the first drive and ended in a traceback."""
    import sys

    monkeypatch.setitem(sys.modules, "matplotlib", None)  # import raises ImportError
    rc, err = _cli(capsys, "demo", "--out", str(tmp_path), "--manoeuvres", "straight")
    assert rc == 1
    assert err.strip() == "estimator-rt: plotting needs matplotlib: pip install 'estimator-rt[plot]'"
    assert not any(tmp_path.iterdir())


@pytest.mark.parametrize("what", ["all", "perf"])
def test_all_estimators_goes_with_bench_accuracy_only(tmp_path, capsys, what):
    """`bench all --all-estimators` was let through by main and refused by the command."""
    rc, err = _cli(capsys, "bench", what, "--all-estimators", "--out", str(tmp_path))
    assert rc == 2 and "--all-estimators goes with `bench accuracy` only" in err
