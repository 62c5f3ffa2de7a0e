import filecmp
import subprocess
import sys
from pathlib import Path

import can
import numpy as np
import pytest

from estimator_rt.config import load_config
from estimator_rt.errors import LogError
from estimator_rt.logtime import CONFIRM_FRAMES
from estimator_rt.offline import read_csv, read_log, replay, replay_file, write_csv
from estimator_rt.outputs import COLUMNS, MU_CONF, MU_LOWER, MU_STATE, Out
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

    import estimator_rt.conditioning as cond
    from estimator_rt.slots import Slot

    j = cond.STEP_SLOTS.index(Slot.YAW_RATE)
    seen = []  # the yaw-rate sample each tick read [deg/s]

    def on_step(est, _t):
        seen.append(round(float(np.degrees(est.conditioning_state[cond.S_STEP_RAW + j])), 9))

    frames = [frame(10.0, 1.0), frame(10.004, 2.0), frame(10.0041, 3.0)]
    res = replay(frames, cfg, on_step=on_step)
    valid = res.outputs[:, Out.INPUT_VALID].astype(int)
    assert res.t_s.tolist() == [10.0, 10.004]
    assert all(v & 1 for v in valid)  # yaw rate slot 0 valid at both ticks
    assert seen == [1.0, 2.0]  # the frame stamped at the tick is in it, the one 0.1 ms later is not


@pytest.mark.parametrize("suffix", [".asc", ".blf", ".csv", ".trc", ".log.gz"])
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
    # every kind python-can reads (a helper's review: the bus replay had stopped reading .csv, .trc
    # and .gz when both replays were given one path check); they store time at µs (asc, csv, trc)
    # or ns (blf) resolution: estimates agree to rounding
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
    with pytest.raises(LogError, match=r"bad.log: line 2 is not a candump -L frame"):
        replay_file(bad, CFG)


# ---------------------------------------------------------------- bad timestamps (audit B)

class _TickBound:
    """``on_step`` that fails the test once a replay ticks past ``limit`` (instead of letting a
    replay that ticks through a stamp of 1e5 s or inf run for minutes)."""

    def __init__(self, limit):
        self.limit, self.ticks = limit, 0

    def __call__(self, estimator, t_tick):
        self.ticks += 1
        assert self.ticks <= self.limit, f"ticked past {self.limit} ticks, at t = {t_tick}"


def _restamped(frames, changes):
    """Copies of ``frames`` (a list of can.Message) with ``changes`` {index: new stamp}."""
    out = []
    for i, m in enumerate(frames):
        out.append(can.Message(timestamp=changes.get(i, m.timestamp), arbitration_id=m.arbitration_id,
                               is_extended_id=m.is_extended_id, is_error_frame=m.is_error_frame,
                               is_remote_frame=m.is_remote_frame, data=m.data))
    return out


@pytest.fixture(scope="module")
def two_seconds(drive):
    """The drive's first 2 s of frames and their replay."""
    frames = list(read_log(drive.log_path))
    frames = [m for m in frames if m.timestamp < frames[0].timestamp + 2.0]
    return frames, replay(frames, CFG)


def _same_as(res, ref, *, frames_rejected):
    assert np.array_equal(res.t_s, ref.t_s)
    assert np.array_equal(res.outputs, ref.outputs, equal_nan=True)
    assert res.frames_rejected == frames_rejected


def test_a_non_finite_stamp_is_a_bad_frame_not_a_tick_to_infinity(two_seconds, caplog):
    frames, _ = two_seconds
    k = len(frames) // 2
    ref = replay(frames[:k] + frames[k + 1:], CFG)
    for bad in (np.inf, np.nan):
        res = replay(_restamped(frames, {k: bad}), CFG, on_step=_TickBound(ref.t_s.size))
        _same_as(res, ref, frames_rejected=1)
        assert res.frames == len(frames) and res.stamps.nonfinite == 1
        assert res.stamps.first_bad[0] == k + 1
    assert f"the first: frame {k + 1}, stamp nan" in caplog.text


def test_a_nan_first_stamp_is_not_an_empty_replay(two_seconds):
    frames, _ = two_seconds
    ref = replay(frames[1:], CFG)
    res = replay(_restamped(frames, {0: np.nan}), CFG, on_step=_TickBound(ref.t_s.size))
    assert ref.t_s.size > 400
    _same_as(res, ref, frames_rejected=1)


@pytest.mark.parametrize("burst", [1, 2, CONFIRM_FRAMES - 1])
def test_frames_restamped_far_ahead_are_outliers_not_the_rest_of_the_drive(two_seconds, burst):
    """Audit B: one frame +100 s mid-drive clamped every later frame onto its time."""
    frames, _ = two_seconds
    k = next(i for i, m in enumerate(frames) if m.timestamp >= frames[0].timestamp + 1.0)
    ref = replay(frames[:k] + frames[k + burst:], CFG)
    moved = _restamped(frames, {i: frames[i].timestamp + 100.0 for i in range(k, k + burst)})
    res = replay(moved, CFG, on_step=_TickBound(ref.t_s.size))
    _same_as(res, ref, frames_rejected=burst)
    assert res.stamps.outliers == burst and res.stamps.gaps == 0


@pytest.mark.parametrize("jump_s", [1e5, 1.7e9])
def test_a_gap_in_log_time_is_ticked_through_for_a_second_then_skipped(two_seconds, caplog, jump_s):
    """The stamps jump ahead and stay there (logger paused; relative vs epoch stamps)."""
    frames, clean = two_seconds
    period = CFG.loop.period_s
    k = next(i for i, m in enumerate(frames) if m.timestamp >= frames[0].timestamp + 1.0)
    moved = _restamped(frames, {i: frames[i].timestamp + jump_s for i in range(k, len(frames))})
    bound = clean.t_s.size + round(1.0 / period) + 2
    res = replay(moved, CFG, on_step=_TickBound(bound))
    assert res.frames_rejected == 0 and res.stamps.gaps == 1
    t_before, t_after = frames[k - 1].timestamp, moved[k].timestamp
    assert res.stamps.first_gap == (k + 1, t_before, t_after)
    # up to the gap, the replay is the clean one
    n = np.searchsorted(clean.t_s, t_before) + 1
    assert np.array_equal(res.outputs[:n], clean.outputs[:n], equal_nan=True)
    # ticks run on for 1 s of the silence, until every input has timed out ...
    in_gap = (res.t_s > t_before) & (res.t_s < t_after)
    assert 1.0 - period < res.t_s[in_gap][-1] - t_before <= 1.0
    assert res.outputs[in_gap][-1, Out.INPUT_VALID] == 0 and res.outputs[in_gap][-1, Out.SIDESLIP_VALID] == 0
    # ... then resume at the first tick of the grid at or after the next frame
    after = res.t_s[res.t_s >= t_after]
    assert t_after <= after[0] < t_after + period
    steps = (res.t_s - res.t_s[0]) / period
    assert np.allclose(steps, np.round(steps), rtol=0, atol=1e-3)  # not re-anchored: t_first + k·period
    assert after.size == pytest.approx(clean.t_s.size - n, abs=2)
    assert res.stamps.gap_skipped_s == pytest.approx(jump_s - 1.0, abs=2 * period)
    assert "1 gap(s) in log time longer than 1 s" in caplog.text


def test_a_log_clock_stepping_back_for_good_loses_no_frame(drive, caplog):
    """Epoch stamps, then relative ones (a logger restarted): before, every frame after the step
    was dropped as behind the log clock. Now the rest replays as a log of its own would."""
    frames = list(read_log(drive.log_path))
    frames = [m for m in frames if m.timestamp < frames[0].timestamp + 4.0]
    k = next(i for i, m in enumerate(frames) if m.timestamp >= frames[0].timestamp + 2.0)
    moved = _restamped(frames, {i: frames[i].timestamp + 1.7e9 for i in range(k)})
    res = replay(moved, CFG)
    tail = replay(frames[k:], CFG)
    s = res.stamps
    assert res.frames_rejected == 0 and s.bad == 0 and s.steps_back == 1 and s.restarts == {k + 1}
    assert s.gaps == 0  # started afresh, but there is no silence in the log
    assert s.first_step_back == (k + 1, moved[k - 1].timestamp, frames[k].timestamp)
    # after the step: started afresh, as many ticks as the rest on its own, the same estimates
    # but for the tick grid's phase (the rest's ticks fall up to one period off its own)
    after = res.outputs[-tail.t_s.size:]
    assert np.all(res.outputs[-tail.t_s.size - 1, [Out.SIDESLIP_VALID, Out.INPUT_VALID]] == 0)
    assert res.t_s[-1] - res.t_s[-tail.t_s.size] == pytest.approx(tail.t_s[-1] - tail.t_s[0], abs=1e-6)
    valid = tail.outputs[:, Out.SIDESLIP_VALID] == 1
    assert valid.mean() > 0.95 and np.sum((after[:, Out.SIDESLIP_VALID] == 1) != valid) <= 2
    valid &= after[:, Out.SIDESLIP_VALID] == 1
    d_beta = np.degrees(after[valid, Out.BETA] - tail.outputs[valid, Out.BETA])
    assert np.sqrt(np.mean(d_beta ** 2)) < 0.05
    assert "log clock stepped back 1 time(s)" in caplog.text


def test_a_short_clock_step_back_goes_on_as_one_stream(drive):
    """A clock corrected back by 0.25 s mid-drive: before, the 0.25 s of frames stamped behind the
    clock were dropped (75 here); now they go on at the clock, with no gap and no reset."""
    frames = list(read_log(drive.log_path))
    frames = [m for m in frames if m.timestamp < frames[0].timestamp + 4.0]
    k = next(i for i, m in enumerate(frames) if m.timestamp >= frames[0].timestamp + 2.0)
    moved = _restamped(frames, {i: frames[i].timestamp - 0.25 for i in range(k, len(frames))})
    res = replay(moved, CFG)
    s = res.stamps
    assert res.frames_rejected == 0 and s.steps_back == 1 and not s.restarts and s.gaps == 0
    # one stream: the ticks run on without a pause, the sideslip output stays valid throughout
    assert np.allclose(np.diff(res.t_s), CFG.loop.period_s)
    span = moved[-1].timestamp + 0.25 - moved[0].timestamp
    assert res.t_s[-1] - res.t_s[0] == pytest.approx(span, abs=0.005)
    after = res.t_s > frames[k].timestamp
    assert np.all(res.outputs[after, Out.SIDESLIP_VALID] == 1)


def test_the_replay_starts_afresh_after_a_gap(two_seconds):
    """The ticks skipped in a gap would have decayed the friction estimates to nothing; without
    the reset, e⁻¹ of the confidence and lower bounds from before came out after the gap."""
    frames, clean = two_seconds
    k = next(i for i, m in enumerate(frames) if m.timestamp >= frames[0].timestamp + 1.6)
    res = replay(_restamped(frames, {i: frames[i].timestamp + 1e5 for i in range(k, len(frames))}), CFG)
    before = clean.outputs[np.searchsorted(clean.t_s, frames[k].timestamp) - 1]
    assert before[MU_CONF].max() > 0.3 and before[MU_LOWER].max() > 0.05
    after = res.outputs[np.searchsorted(res.t_s, frames[k].timestamp + 1e5)]
    assert np.all(after[MU_CONF] == 0) and np.all(after[MU_LOWER] == 0) and np.all(after[MU_STATE] == 0)
    assert np.all(after[MU_CONF] == clean.outputs[0, MU_CONF])


def test_cli_offline_says_what_it_did_with_bad_stamps(drive, tmp_path):
    lines = drive.log_path.read_text(encoding="utf-8").splitlines()[:600]
    lines[0] = "(nan)" + lines[0][lines[0].index(")") + 1:]
    lines[100] = "(inf)" + lines[100][lines[100].index(")") + 1:]
    for i in range(300, len(lines)):  # a gap of 1e5 s before line 301
        stamp, rest = lines[i][1:].split(")", 1)
        lines[i] = f"({float(stamp) + 1e5:.6f}){rest}"
    log = tmp_path / "bad_stamps.log"
    log.write_text("\n".join(lines) + "\n", encoding="utf-8")
    est = tmp_path / "est.csv"
    p = subprocess.run([sys.executable, "-m", "estimator_rt.cli", "offline", str(log), "--out", str(est)],
                       capture_output=True, text=True, timeout=120)
    assert p.returncode == 0, p.stderr
    assert "Traceback" not in p.stderr
    assert "2 frame(s) not used for their timestamps (2 not finite" in p.stderr
    assert "the first: frame 1, stamp nan" in p.stderr
    assert "1 gap(s) in log time" in p.stderr and "before frame 301" in p.stderr
    assert "600 frames (2 not used, 2 of them for their timestamps), 1 gap(s) in log time" in p.stdout
    t = read_csv(est)["t_s"]
    span = float(lines[-1][1:].split(")")[0]) - 1e5 - float(lines[1][1:].split(")")[0])
    assert t.size <= (span + 1.0) / CFG.loop.period_s + 2  # the frames' own time plus 1 s of the gap


def test_a_log_of_no_usable_stamps_is_a_clear_error(tmp_path):
    log = tmp_path / "nan.log"
    log.write_text("(nan) can0 1C0#38C03601 R\n(inf) can0 1C0#38C03601 R\n"
                   "(1700000000000000000.0) can0 1C0#38C03601 R\n", encoding="utf-8")  # epoch ns
    with pytest.raises(LogError, match="no frame with a usable timestamp .*2 stamps not finite, 1 beyond"):
        replay_file(log, CFG)
