import filecmp
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from estimator_rt.config import load_config
from estimator_rt.errors import LogError
from estimator_rt.offline import read_csv, read_log, replay, replay_file, write_csv
from estimator_rt.outputs import COLUMNS, Out
from estimator_rt.sim import simulate

ROOT = Path(__file__).resolve().parent.parent
CFG = load_config(ROOT / "config" / "default.yaml")


@pytest.fixture(scope="module")
def drive(tmp_path_factory):
    out = tmp_path_factory.mktemp("drive")
    return simulate("braking_mu_step_strong", CFG.vehicle, out, seed=3, noise=True)


def test_same_log_and_config_give_bit_identical_csv(drive, tmp_path):
    a, b = tmp_path / "a.csv", tmp_path / "b.csv"
    write_csv(replay_file(drive.log_path, CFG), a)
    write_csv(replay_file(drive.log_path, CFG), b)
    assert filecmp.cmp(a, b, shallow=False)
    cols = read_csv(a)
    assert list(cols) == ["t_s", *COLUMNS]
    # the CSV round-trips the float64 values exactly
    res = replay_file(drive.log_path, CFG)
    assert np.array_equal(cols["beta"], res.outputs[:, Out.BETA], equal_nan=True)


def test_ticks_every_period_of_log_time(drive):
    res = replay_file(drive.log_path, CFG)
    dt = np.diff(res.t_s)
    assert np.allclose(dt, CFG.loop.period_s, atol=1e-9)
    frames = list(read_log(drive.log_path))
    assert res.t_s[0] == frames[0].timestamp
    assert res.t_s[-1] <= frames[-1].timestamp < res.t_s[-1] + CFG.loop.period_s
    assert res.frames == len(frames) and res.frames_rejected == 0


def test_tick_sees_frames_stamped_at_or_before_it():
    cfg = CFG
    yaw = cfg.signals["yaw_rate"]
    import cantools

    db = cantools.database.load_file(str(cfg.dbc[0]))
    msg = db.get_message_by_name(yaw.message)
    values = {s.name: 0 for s in msg.signals}

    def frame(t, deg_s):
        v = dict(values, YawRate=deg_s)
        return can.Message(timestamp=t, arbitration_id=msg.frame_id, data=msg.encode(v), is_extended_id=False)

    frames = [frame(10.0, 1.0), frame(10.004, 2.0), frame(10.0041, 3.0)]
    res = replay(frames, cfg)
    valid = res.outputs[:, Out.INPUT_VALID].astype(int)
    assert res.t_s.tolist() == [10.0, 10.004]
    assert all(v & 1 for v in valid)  # yaw rate slot 0 valid at both ticks


@pytest.mark.parametrize("suffix", [".asc", ".blf"])
def test_asc_and_blf_logs_give_the_same_estimates(drive, tmp_path, suffix):
    converted = tmp_path / f"drive{suffix}"
    with can.Logger(str(converted)) as writer:
        for msg in read_log(drive.log_path):
            writer.on_message_received(msg)
    ref = replay_file(drive.log_path, CFG)
    got = replay_file(converted, CFG)
    assert got.frames == ref.frames
    n = min(ref.t_s.size, got.t_s.size)
    assert abs(ref.t_s.size - got.t_s.size) <= 1
    # the formats store time at µs (asc) or ns (blf) resolution; estimates agree to rounding
    np.testing.assert_allclose(got.outputs[:n, Out.BETA], ref.outputs[:n, Out.BETA], atol=1e-6, rtol=0)


def test_bad_logs_are_clear_errors(tmp_path):
    with pytest.raises(LogError, match="no such file"):
        replay_file(tmp_path / "none.log", CFG)
    with pytest.raises(LogError, match="unknown log format"):
        replay_file(tmp_path / "drive.mf4x", CFG)
    empty = tmp_path / "empty.log"
    empty.write_text("")
    with pytest.raises(LogError, match="no frames"):
        replay_file(empty, CFG)


def test_error_and_unknown_frames_are_counted_not_fatal():
    frames = [
        can.Message(timestamp=1.0, arbitration_id=0x7FF, data=b"\x01\x02"),
        can.Message(timestamp=1.001, is_error_frame=True),
        can.Message(timestamp=1.002, arbitration_id=0x130, data=b"\x00"),  # IMU, far too short
    ]
    res = replay(frames, CFG)
    assert res.frames == 3 and res.frames_rejected == 3
    assert np.all(res.outputs[:, Out.SIDESLIP_VALID] == 0)


def test_cli_offline_evaluate_and_plot(drive, tmp_path):
    est = tmp_path / "est.csv"
    png = tmp_path / "eval.png"
    run = [sys.executable, "-m", "estimator_rt.cli"]
    p = subprocess.run([*run, "offline", str(drive.log_path), "--out", str(est)], capture_output=True,
                       text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "× real time" in p.stdout
    p = subprocess.run([*run, "evaluate", "--estimates", str(est), "--truth", str(drive.truth_path),
                        "--plot", str(png)], capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "β RMSE" in p.stdout and "μ MAE" in p.stdout
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    p = subprocess.run([*run, "offline", str(tmp_path / "missing.log"), "--out", str(est)],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 1 and p.stderr.count("\n") == 1 and "no such file" in p.stderr


def test_cli_demo_simulates_replays_and_plots(tmp_path):
    """The Quick start's first command, on one short drive."""
    pytest.importorskip("matplotlib")
    p = subprocess.run([sys.executable, "-m", "estimator_rt.cli", "demo", "--out", str(tmp_path),
                        "--manoeuvres", "braking_mu_step_strong"],
                       capture_output=True, text=True, timeout=300)
    assert p.returncode == 0, p.stderr
    assert "## braking_mu_step_strong" in p.stdout and "β RMSE" in p.stdout and "μ MAE" in p.stdout
    png = tmp_path / "braking_mu_step_strong.png"
    assert png.stat().st_size > 10_000 and png.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    est = read_csv(tmp_path / "braking_mu_step_strong_estimates.csv")
    assert np.any(est["mu_state_fl"] == 2)  # the drive's strong braking is claimed somewhere


def test_fast_candump_reader_reads_what_python_can_reads(drive, tmp_path):
    from estimator_rt.offline import _candump_frames

    odd = tmp_path / "odd.log"
    odd.write_text("(1.000001) vcan0 123#DEADBEEF\n\n(1.5) can1 1ABCDEF0#0102 R\n(2.25) vcan0 7FF#R\n"
                   "(2.5) vcan0 123#R4\n(3.0) vcan0 20000080#0000000000000000\n(3.5) vcan0 456##1A1B2C\n"
                   "(4.0) vcan0 10#ABC T\n", encoding="utf-8")
    for path in (drive.log_path, odd):
        ours = list(_candump_frames(Path(path)))
        theirs = list(read_log(path))
        assert len(ours) == len(theirs) > 0
        for a, b in zip(ours, theirs, strict=True):
            assert (a.timestamp, a.arbitration_id, a.is_extended_id, a.is_remote_frame, a.is_error_frame) == \
                (b.timestamp, b.arbitration_id, b.is_extended_id, b.is_remote_frame, b.is_error_frame)
            assert bytes(a.data) == bytes(b.data or b"")
    # replay through either reader: the same estimates, bit for bit
    via_can = replay(read_log(drive.log_path), CFG)
    fast = replay_file(drive.log_path, CFG)
    assert np.array_equal(via_can.outputs, fast.outputs, equal_nan=True)
    assert np.array_equal(via_can.t_s, fast.t_s)


def test_fast_candump_reader_rejects_a_malformed_line(tmp_path):
    bad = tmp_path / "bad.log"
    bad.write_text("(1.0) vcan0 123#DEADBEEF\n(1.1) vcan0 12G#00\n", encoding="utf-8")
    with pytest.raises(LogError, match="malformed"):
        replay_file(bad, CFG)
