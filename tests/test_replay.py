"""``estimator-rt replay`` on python-can's ``virtual`` interface: content, pace, speed, loop, formats.

Each test plays onto a virtual channel of its own and a receiver on the same channel records what
arrived and when (the virtual bus stamps frames with ``time.time()`` as they are sent). The frames
expected are computed here from the log with a plain twin of the replay's time line.
"""

from __future__ import annotations

import io
import itertools
import threading
import time
from pathlib import Path

import can
import numpy as np
import pytest

from estimator_rt import cli
from estimator_rt.config import load_config
from estimator_rt.errors import BusError, LogError
from estimator_rt.replay import MAX_CONSECUTIVE_SEND_ERRORS, play
from estimator_rt.sim import simulate

REPO = Path(__file__).resolve().parent.parent
_channels = itertools.count()


@pytest.fixture(scope="module")
def sim_log(tmp_path_factory) -> Path:
    cfg = load_config(REPO / "config" / "default.yaml")
    return simulate("sine_steer", cfg.vehicle, tmp_path_factory.mktemp("sim"), seed=0).log_path


@pytest.fixture
def channel() -> str:
    return f"replay-test-{next(_channels)}"


class Receiver:
    """Collects every frame on a virtual channel in a thread (as a listening ECU would)."""

    def __init__(self, channel: str):
        self.bus = can.Bus(interface="virtual", channel=channel)
        self.frames: list[can.Message] = []
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, daemon=True)
        self._thread.start()

    def _run(self):
        while not self._stop.is_set():
            msg = self.bus.recv(0.01)
            if msg is not None:
                self.frames.append(msg)

    def close(self) -> list[can.Message]:
        time.sleep(0.05)
        self._stop.set()
        self._thread.join()
        self.bus.shutdown()
        return self.frames


def expected_timeline(path: Path, speed: float, loop: bool, duration_s: float | None):
    """Plain twin of replay._Timeline: (playback time [s], message) of every frame to be sent."""
    frames = list(can.LogReader(str(path)))
    t0 = frames[0].timestamp
    span = frames[-1].timestamp - t0
    shift = span + span / (len(frames) - 1)
    out = []
    for k in itertools.count():
        for m in frames:
            t = (k * shift + m.timestamp - t0) / speed
            if duration_s is not None and t > duration_s:
                return out
            if not m.is_error_frame:
                out.append((t, m))
        if not loop:
            return out


def _key(m: can.Message):
    return m.arbitration_id, m.is_extended_id, m.is_remote_frame, bytes(m.data)


def _check_pace(received, expected, t_call, tolerance_s):
    """Playback starts within 0.1 s of ``t_call`` (the ``time.time()`` just before ``play``: opening the
    log), and from the first frame on no frame goes out early and the typical one within tolerance_s."""
    arrival = np.array([m.timestamp for m in received])
    intended = np.array([t for t, _ in expected])
    assert 0.0 <= arrival[0] - t_call < 0.1
    lateness = (arrival - arrival[0]) - (intended - intended[0])
    assert lateness.min() > -1e-3, f"a frame went out {-lateness.min() * 1e3:.1f} ms early"
    assert np.median(lateness) < tolerance_s, f"median lateness {np.median(lateness) * 1e3:.1f} ms"
    return lateness


def test_sends_the_logs_frames_at_their_recorded_pace(sim_log, channel):
    rx = Receiver(channel)
    with can.Bus(interface="virtual", channel=channel) as bus:
        t_call = time.time()
        stats = play(sim_log, bus, duration_s=1.0)
    received = rx.close()
    expected = expected_timeline(sim_log, 1.0, False, 1.0)
    assert stats.frames_sent == len(expected) == len(received) > 400
    assert [_key(m) for m in received] == [_key(m) for _, m in expected]
    _check_pace(received, expected, t_call, 0.005)
    assert 0.98 < stats.wall_s < 1.5
    assert stats.passes == 1 and stats.send_errors == 0 and not stats.stopped


def test_speed_scales_the_pace(sim_log, channel):
    rx = Receiver(channel)
    with can.Bus(interface="virtual", channel=channel) as bus:
        t_call = time.time()
        stats = play(sim_log, bus, speed=4.0, duration_s=0.5)
    received = rx.close()
    expected = expected_timeline(sim_log, 4.0, False, 0.5)
    assert stats.frames_sent == len(expected) == len(received)
    # 0.5 s of playback at 4× covers 2 s of the log.
    assert expected[-1][1].timestamp - expected[0][1].timestamp == pytest.approx(2.0, abs=0.011)
    assert [_key(m) for m in received] == [_key(m) for _, m in expected]
    _check_pace(received, expected, t_call, 0.005)
    assert 0.49 < stats.wall_s < 1.0


def test_loop_starts_over_until_the_duration(sim_log, channel, tmp_path):
    short = tmp_path / "short.log"
    lines = [line for line in sim_log.read_text().splitlines() if float(line[1:line.index(")")]) < 0.3]
    short.write_text("\n".join(lines) + "\n")
    rx = Receiver(channel)
    with can.Bus(interface="virtual", channel=channel) as bus:
        t_call = time.time()
        stats = play(short, bus, loop=True, duration_s=1.0)
    received = rx.close()
    expected = expected_timeline(short, 1.0, True, 1.0)
    assert stats.passes == 4  # 0.3 s passes: three whole ones and part of a fourth in 1 s
    assert stats.log_span_s == pytest.approx(0.3, abs=0.01)
    assert stats.frames_sent == len(expected) == len(received) > 3 * len(lines)
    assert [_key(m) for m in received] == [_key(m) for _, m in expected]
    _check_pace(received, expected, t_call, 0.005)


def test_reads_a_real_cars_candump_log_with_remote_extended_and_error_frames(tmp_path, channel):
    log = tmp_path / "car.log"
    log.write_text("(1700000000.100000) can0 1A0#0011223344556677\n"
                   "(1700000000.110000) can0 12345678#DEADBEEF\n"
                   "(1700000000.120000) can0 7DF#R\n"
                   "(1700000000.130000) can0 20000080#0000000000000000\n"
                   "(1700000000.140000) can0 0C4#01\n")
    rx = Receiver(channel)
    with can.Bus(interface="virtual", channel=channel) as bus:
        stats = play(log, bus)
    received = rx.close()
    assert stats.frames_sent == 4 and stats.frames_skipped == 1
    assert [_key(m) for m in received] == [
        (0x1A0, False, False, bytes.fromhex("0011223344556677")),
        (0x12345678, True, False, b"\xde\xad\xbe\xef"),
        (0x7DF, False, True, b""), (0x0C4, False, False, b"\x01")]
    # Paced like the log (the skipped error frame keeps its slot), checked per frame as the other
    # pace tests do: never early, the typical frame on time. One host stall on this VM (tens of
    # ms, README "Tests", the timing-budget run) makes one frame late, not the pace wrong.
    arrival = np.array([m.timestamp for m in received])
    lateness = (arrival - arrival[0]) - np.array([0.0, 0.01, 0.02, 0.04])
    assert lateness.min() > -1e-3, f"a frame went out {-lateness.min() * 1e3:.1f} ms early"
    assert np.median(lateness) < 0.01, f"median lateness {np.median(lateness) * 1e3:.1f} ms"


@pytest.mark.parametrize("suffix", [".asc", ".csv", ".trc", ".log.gz"])
def test_reads_asc_logs(tmp_path, channel, suffix):
    """And every other kind python-can reads (.csv, .trc, .gz were refused for a while)."""
    path = tmp_path / f"drive{suffix}"
    sent = [can.Message(timestamp=10.0 + 0.01 * i, arbitration_id=0x130 + i, data=bytes([i] * 8),
                        is_extended_id=False) for i in range(5)]
    with can.Logger(str(path)) as w:
        for m in sent:
            w.on_message_received(m)
    rx = Receiver(channel)
    with can.Bus(interface="virtual", channel=channel) as bus:
        stats = play(path, bus)
    assert stats.frames_sent == 5
    assert [_key(m) for m in rx.close()] == [_key(m) for m in sent]


def test_progress_line_and_stop(sim_log, channel):
    stream = io.StringIO()
    with can.Bus(interface="virtual", channel=channel) as bus:
        t0 = time.monotonic()
        stats = play(sim_log, bus, status_stream=stream, status_every_s=0.1,
                     should_stop=lambda: time.monotonic() - t0 > 0.45)
        elapsed_s = time.monotonic() - t0
    lines = stream.getvalue().splitlines()
    # play() starts its own clock after reading the log, so its wall time is a little under ours.
    assert stats.stopped and 0.45 < elapsed_s < 0.7
    assert 0.3 < stats.wall_s <= elapsed_s
    assert 4 <= len(lines) <= 7
    assert lines[-1].startswith(f"replay {sim_log.name} → Virtual bus channel {channel} at 1×: pass 1, ")
    assert lines[-1].endswith(f"{stats.frames_sent} frames sent")


class _RefusingBus(can.BusABC):
    """A bus that refuses every send (a gone interface), or every other one (a busy one)."""

    def __init__(self, every: int):
        super().__init__(channel="refusing")
        self.every, self.n = every, 0
        self.channel_info = "refusing bus"

    def send(self, msg, timeout=None):
        self.n += 1
        if self.n % self.every == 0:
            raise can.CanOperationError("No buffer space available")

    def _recv_internal(self, timeout):
        return None, False


def test_refused_sends_are_counted_then_fatal(sim_log):
    stats = play(sim_log, _RefusingBus(every=2), speed=50.0, duration_s=0.02)
    assert stats.send_errors == stats.frames_sent > 10
    with pytest.raises(BusError, match=f"refusing bus: {MAX_CONSECUTIVE_SEND_ERRORS} sends refused in a row"):
        play(sim_log, _RefusingBus(every=1), speed=100.0)


def test_bad_logs_and_arguments(tmp_path, channel):
    with can.Bus(interface="virtual", channel=channel) as bus:
        with pytest.raises(LogError, match="no such file"):
            play(tmp_path / "missing.log", bus)
        empty = tmp_path / "empty.log"
        empty.write_text("")
        with pytest.raises(LogError, match="no frames"):
            play(empty, bus)
        with pytest.raises(ValueError, match="speed"):
            play(empty, bus, speed=0.0)
        with pytest.raises(ValueError, match="duration"):
            play(empty, bus, duration_s=float("nan"))


def test_cli_replays_onto_a_virtual_channel(sim_log, channel, capsys):
    rx = Receiver(channel)
    rc = cli.main(["replay", str(sim_log), "--interface", "virtual", "--channel", channel,
                   "--speed", "2", "--duration", "0.25"])
    received = rx.close()
    out, err = capsys.readouterr()
    expected = expected_timeline(sim_log, 2.0, False, 0.25)
    assert rc == 0
    assert len(received) == len(expected)
    assert out == f"{sim_log}: {len(expected)} frames sent to virtual:{channel} in 1 pass(es), " \
                  f"{out.split(' pass(es), ')[1].split(' s wall')[0]} s wall\n"
    assert err.startswith(f"replay {sim_log.name} → Virtual bus channel {channel} at 2×: pass 1, ")


def test_cli_errors_are_one_line_with_exit_codes(sim_log, tmp_path, capsys):
    assert cli.main(["replay", str(sim_log), "--interface", "nope", "--channel", "x"]) == 2
    assert capsys.readouterr().err.startswith("estimator-rt: unknown CAN interface 'nope'; python-can has: ")
    assert cli.main(["replay", str(tmp_path / "gone.log"), "--interface", "virtual", "--channel", "x"]) == 1
    assert capsys.readouterr().err == f"estimator-rt: {tmp_path / 'gone.log'}: no such file\n"
    for bad in ("0", "-1", "inf", "fast"):
        with pytest.raises(SystemExit) as exc:
            cli.main(["replay", str(sim_log), "--channel", "x", "--speed", bad])
        assert exc.value.code == 2
    capsys.readouterr()
