"""Tests of estimator_rt.loop: deadlines, missed ticks, measurements, status, same path as offline.

The loop runs on an injected clock and bus here (``FakeClock``, ``FakeBus``): receive timeouts
and slow steps advance fake time, so every count is exact and no VM stall can disturb it. The
real-time runs on python-can's ``virtual`` interface are in tests/test_service.py.
"""

from __future__ import annotations

import errno
import logging
import os
import subprocess
import sys
import tracemalloc
from collections import deque
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from estimator_rt.config import load_config
from estimator_rt.estimator import Estimator
from estimator_rt.io.bus import BusFault, BusLink
from estimator_rt.io.codec import load_codec
from estimator_rt.loop import Loop, _window_stats, reinit_count, window_stats
from estimator_rt.offline import read_log, replay
from estimator_rt.outputs import Out
from estimator_rt.sim import simulate
from estimator_rt.slots import Slot

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "config" / "default.yaml")
DB = cantools.database.load_file(str(ROOT / "dbc" / "estimator_rt.dbc"))
P_NS = 4_000_000
STEP_CPU_NS = 300_000
RECV_CPU_NS = 2_000


class FakeClock:
    """Monotonic and CPU time that move only when told to."""

    def __init__(self, t_ns: int = 1_000_000_000_000):
        self.t = t_ns
        self.cpu = 0

    def now_ns(self) -> int:
        return self.t

    def cpu_ns(self) -> int:
        return self.cpu

    def wall_ns(self) -> int:
        """The fake wall clock runs on the monotonic one's epoch: frames stamped with their fake
        arrival time (``FakeBus``) are plausible receive timestamps."""
        return self.t

    def sleep(self, seconds: float) -> None:
        self.t += int(round(seconds * 1e9))


class FakeBus:
    """A bus whose frames arrive at given fake times; a receive timeout advances the clock."""

    def __init__(self, clock: FakeClock, frames=(), fail_recv_at_ns: int | None = None, record=True):
        self.clock = clock
        self.frames = deque(frames)  # (t_ns, can.Message), sorted
        self.fail_recv_at_ns = fail_recv_at_ns
        self.record = record
        self.sent = []  # (t_ns, frame_id, payload)
        self.n_sent = 0
        self.closed = False

    def recv(self, timeout):
        if self.closed:
            raise can.CanOperationError("Cannot operate on a closed bus")
        self.clock.cpu += RECV_CPU_NS
        limit = self.clock.t + int(round(timeout * 1e9))
        if self.fail_recv_at_ns is not None and self.fail_recv_at_ns <= limit:
            self.clock.t = max(self.clock.t, self.fail_recv_at_ns)
            self.fail_recv_at_ns = None
            raise can.CanOperationError("Failed to receive: Network is down", errno.ENETDOWN)
        if self.frames and self.frames[0][0] <= limit:
            t, msg = self.frames.popleft()
            self.clock.t = max(self.clock.t, t)
            return msg
        self.clock.t = limit
        return None

    def send(self, msg, timeout=None):
        if self.closed:
            raise can.CanOperationError("Cannot operate on a closed bus")
        self.n_sent += 1
        if self.record:
            self.sent.append((self.clock.t, msg.arbitration_id, bytes(msg.data)))

    def shutdown(self):
        self.closed = True


class TimedEstimator(Estimator):
    """The real estimator, plus fake CPU cost, injected slow steps and a record of every tick."""

    def __init__(self, cfg, decoder, clock, slow=None, keep_outputs=False, record=True, frozen_check=False):
        # The fake buses' IMU frames repeat one value: without the quanta no slot is tested for it.
        super().__init__(cfg, decoder.timeouts_s, decoder.mapped, decoder.quanta_si if frozen_check else None)
        self.record = record
        self.clock = clock
        self.slow = slow or {}
        self.keep_outputs = keep_outputs
        self.ticks = []
        self.outputs = []
        self.finite_inputs = []

    def step(self, inputs, t_s):
        extra = self.slow.get(len(self.ticks), 0)
        if self.record:
            self.ticks.append(t_s)
            self.finite_inputs.append(int(np.isfinite(inputs.value).sum()))
        self.clock.t += extra
        self.clock.cpu += STEP_CPU_NS + extra
        out = super().step(inputs, t_s)
        if self.keep_outputs:
            self.outputs.append(out.copy())
        return out


def make_loop(clock, buses, cfg=CFG, slow=None, keep_outputs=False, housekeeping=None, record=True,
              frozen_check=False):
    """Loop over fake buses: the first from ``buses`` at open, the next at each reopen."""
    decoder, encoder = load_codec(cfg)
    est = TimedEstimator(cfg, decoder, clock, slow, keep_outputs, record, frozen_check)
    opened = []

    def opener(_cfg, _filters):
        item = buses.pop(0)
        if isinstance(item, Exception):
            raise item
        opened.append(item)
        return item

    link = BusLink(cfg.bus, decoder.can_filters, opener=opener, clock=clock)
    link.open()
    loop = Loop(cfg, est, decoder, encoder, link, clock=clock, housekeeping=housekeeping)
    loop.warm_up()
    est.ticks.clear()  # the warm-up step is not a tick
    est.finite_inputs.clear()
    est.outputs.clear()
    return loop, est, opened


def decoded(sent, name):
    msg = DB.get_message_by_name(name)
    return [(t, DB.decode_message(fid, data, decode_choices=False)) for t, fid, data in sent
            if fid == msg.frame_id]


# ------------------------------------------------------------------ window stats kernel


def twin_window_stats(ring, head, n):
    """max and nearest-rank p99 by numpy: the newest n entries, np.percentile(inverted_cdf)."""
    if n == 0:
        return 0, 0
    newest = np.roll(ring, -head)[ring.size - n:]
    return int(newest.max()), int(np.percentile(newest, 99, method="inverted_cdf"))


@pytest.mark.parametrize("size", [1, 7, 250, 2500])
def test_twin_window_stats(size):
    rng = np.random.default_rng(size)
    scratch = np.zeros(size, dtype=np.int64)
    out = np.zeros(2, dtype=np.int64)
    for _ in range(40):
        ring = rng.integers(0, 10**7, size).astype(np.int64)
        if rng.random() < 0.3:
            ring[rng.integers(0, size, 3)] = 10**9  # a few outliers, as a VM stall leaves them
        head, n = int(rng.integers(0, size)), int(rng.integers(0, size + 1))
        _window_stats(ring, head, n, scratch, out)
        assert tuple(out) == twin_window_stats(ring, head, n)


def test_twin_window_stats_p99_rank():
    ring = np.arange(1, 251, dtype=np.int64)  # 1..250: rank ceil(0.99·250) = 248
    out = np.zeros(2, dtype=np.int64)
    window_stats(ring, 0, 250, np.zeros(250, dtype=np.int64), out)
    assert tuple(out) == (250, 248)
    window_stats(ring, 0, 100, np.zeros(250, dtype=np.int64), out)  # newest 100: 151..250
    assert tuple(out) == (250, 249)
    with pytest.raises(ValueError):
        window_stats(ring, 0, 251, np.zeros(250, dtype=np.int64), out)


@pytest.mark.skipif(os.environ.get("NUMBA_DISABLE_JIT") == "1", reason="already running without JIT")
def test_twins_pass_without_jit():
    env = dict(os.environ, NUMBA_DISABLE_JIT="1", PYTHONPATH=str(ROOT))
    proc = subprocess.run(
        [sys.executable, "-m", "pytest", "-q", "-p", "no:cacheprovider", str(Path(__file__)), "-k", "twin",
         "-x"],
        cwd=ROOT, env=env, capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]


# ------------------------------------------------------------------ deadlines


def test_slow_steps_count_missed_ticks_and_never_shift_the_schedule():
    clock = FakeClock()
    bus = FakeBus(clock)
    # Cycle 10 takes 2.5 periods, cycle 50 1.5 periods, cycle 100 is a 250 ms VM-like stall.
    slow = {10: 10_000_000, 50: 6_000_000, 100: 250_000_000}
    loop, est, _ = make_loop(clock, [bus], slow=slow)
    loop.run(max_cycles=300)

    assert loop.cycles == 300
    # 2.5 P late: one deadline skipped; 1.5 P: none (the next tick is half a period late);
    # 62.5 P: the 61 deadlines it slept through after the next one.
    assert loop.missed == 1 + 0 + 61
    k = np.array(est.ticks) / (P_NS * 1e-9)
    assert np.allclose(k, np.round(k), atol=1e-6)  # every tick exactly on t0 + k·P
    k = np.round(k).astype(int)
    skipped = sorted(set(range(1, k[-1] + 1)) - set(k.tolist()))
    assert skipped == [12] + list(range(103, 164))
    late = loop.lateness_ns[:300]
    assert late[11] == late[51] == late[101] == P_NS // 2
    assert np.count_nonzero(late) == 3
    # CPU per cycle: receive calls plus the step, exactly, including the slow ones.
    cpu = loop.cpu_ns[:300]
    assert cpu[100] > 250_000_000 and cpu[10] > 10_000_000
    assert np.all(cpu[[0, 5, 200]] >= STEP_CPU_NS)

    # Frames: EST_Sideslip, EST_Friction and EST_FrictionState once per tick, at the tick, in that
    # order; status and health 1 in 25.
    side = decoded(bus.sent, "EST_Sideslip")
    fric = decoded(bus.sent, "EST_Friction")
    fstate = decoded(bus.sent, "EST_FrictionState")
    status = decoded(bus.sent, "EST_Status")
    health = decoded(bus.sent, "EST_Health")
    assert len(side) == len(fric) == len(fstate) == 300 and len(status) == len(health) == 12
    assert [d["ES_Counter"] for _, d in side[:20]] == [i % 16 for i in range(20)]
    assert [d["EFS_Counter"] for _, d in fstate[:20]] == [i % 16 for i in range(20)]
    assert [t for t, _ in fstate] == [t for t, _ in side]
    every = {DB.get_message_by_name(n).frame_id
             for n in ("EST_Sideslip", "EST_Friction", "EST_FrictionState")}
    assert [fid for _t, fid, _d in bus.sent if fid in every] == [0x300, 0x301, 0x304] * 300
    assert [d["CycleCounter"] for _, d in status] == list(range(0, 300, 25))
    assert status[-1][1]["MissedDeadlines"] == 62
    # The 250 ms cycle (100) is inside the 1 s window of the status at cycle 275: max saturates.
    assert status[-1][1]["CpuTimeMax"] == 5100
    assert status[-1][1]["CpuTimeP99"] == pytest.approx((STEP_CPU_NS + RECV_CPU_NS) / 1e3, abs=20)
    assert health[-1][1]["LatenessMax"] == pytest.approx(2.0)
    assert "missed 62" in loop.summary()


def test_status_reports_stale_inputs_and_reinitialisations():
    clock = FakeClock()
    imu = DB.get_message_by_name("IMU_Data")
    t_start = clock.t
    frames = []
    for i in range(100):  # IMU every 10 ms from 50 ms to 1.04 s, nothing else
        data = imu.encode({s.name: 0 for s in imu.signals} | {"YawRate": 1.0})
        msg = can.Message(arbitration_id=imu.frame_id, data=data, is_extended_id=False)
        frames.append((t_start + (5 + i) * 10_000_000, msg))
    bus = FakeBus(clock, frames)

    def corrupt(loop, now_ns):  # NaN particles: each wheel's filter re-initialises at its next step
        if loop.cycles == 150:
            loop.estimator.friction.mu[:] = np.nan

    loop, est, _ = make_loop(clock, [bus], housekeeping=corrupt)
    loop.run(max_cycles=300)
    health = [d for _, d in decoded(bus.sent, "EST_Health")]
    mapped = sum(1 << int(s) for s in np.flatnonzero(loop.decoder.mapped))
    imu_bits = (1 << Slot.YAW_RATE) | (1 << Slot.ACCEL_X) | (1 << Slot.ACCEL_Y)
    assert health[0]["StaleInputs"] == mapped  # nothing received before the first tick
    assert health[4]["StaleInputs"] == mapped & ~imu_bits  # at 0.4 s the IMU is live
    assert health[-1]["StaleInputs"] == mapped  # 1.1 s: 60 ms after the last IMU frame
    assert health[0]["FilterReinits"] == 0 and health[-1]["FilterReinits"] == 4 == reinit_count(est)
    assert all(h["BusFault"] == 0 and h["BusErrors"] == 0 for h in health)
    assert loop.frames_rx == 100 and loop.frames_bad == 0


def test_stop_request_ends_after_the_current_cycle_with_its_frames_sent():
    clock = FakeClock()
    bus = FakeBus(clock)

    def housekeeping(loop, now_ns):
        if loop.cycles == 50:
            loop.request_stop()

    loop, est, _ = make_loop(clock, [bus], housekeeping=housekeeping)
    loop.run()
    assert loop.cycles == 51
    assert len(decoded(bus.sent, "EST_Sideslip")) == 51
    assert bus.sent[-1][0] == loop.t0_ns + 51 * P_NS  # the last tick's frames, at its deadline


# ------------------------------------------------------------------ same path as offline


@pytest.fixture(scope="module")
def braking_drive(tmp_path_factory):
    sim = simulate("braking_mu_step_strong", CFG.vehicle, tmp_path_factory.mktemp("drive"), seed=5,
                   noise=True)
    frames = list(read_log(sim.log_path))
    return frames, replay(frames, CFG)


@pytest.mark.parametrize("late", [False, True], ids=["on_time", "late_wakeups"])
def test_fake_clock_replay_equals_offline(braking_drive, late):
    """The live loop on fake time gives offline's estimates; also when every 9th step overruns
    by 1.5 periods, so the next tick wakes half a period late with frames queued that arrived
    before its deadline (taken by their receive stamps) and after it (held for the tick after)."""
    frames, ref = braking_drive
    t_first = frames[0].timestamp
    # Offline ticks at t_first + k·P; put the loop's first deadline (t0 + P) on t_first.
    clock = FakeClock(int(round(t_first * 1e9)) - P_NS)
    timed = [(int(round(m.timestamp * 1e9)), m) for m in frames]
    bus = FakeBus(clock, timed, record=False)
    slow = {i: 3 * P_NS // 2 for i in range(5, ref.t_s.size, 9)} if late else None
    loop, est, _ = make_loop(clock, [bus], keep_outputs=True, slow=slow)
    loop.run(max_cycles=ref.t_s.size)
    assert loop.missed == 0
    if late:
        assert np.count_nonzero(loop.lateness_ns) > 10
    live = np.array(est.outputs)
    t_last_tick = ref.t_s[-1]
    # Every frame up to the last tick was decoded (one that arrived after it may be held).
    assert loop.frames_rx - (1 if late else 0) <= sum(m.timestamp <= t_last_tick for m in frames) \
        <= loop.frames_rx and loop.frames_bad == 0
    assert np.allclose(np.array(est.ticks) + t_first - P_NS * 1e-9, ref.t_s, rtol=0, atol=1e-9)
    # Same frames at the same tick times: the same estimates, up to the ns rounding of the
    # fake clock's receive times (offline keeps the log's float seconds).
    np.testing.assert_allclose(live, ref.outputs, rtol=0, atol=1e-9, equal_nan=True)
    assert np.nanmax(np.abs(ref.outputs[:, Out.BETA])) > 0 and ref.outputs[:, Out.FRICTION_VALID].any()


@pytest.mark.parametrize("stamped", [True, False], ids=["stamped", "unstamped"])
def test_each_tick_sees_the_frames_that_arrived_before_it_with_or_without_receive_stamps(stamped):
    """Stamped frames are taken in one drain after the sleep to the deadline, by their stamps.
    After a frame without a usable stamp the loop reads each frame as it arrives, so its read
    time is its arrival: from the second tick on, the tick's IMU receive time is that of the
    newest frame that arrived before the deadline either way (4 frames a period). Only the first
    tick's unstamped frames, read in a drain at the deadline, carry the deadline as their time."""
    clock = FakeClock()
    t0 = clock.t
    imu = DB.get_message_by_name("IMU_Data")
    data = imu.encode({s.name: 0 for s in imu.signals})
    times = [t0 + P_NS // 8 + i * P_NS // 4 for i in range(200)]
    frames = [(t, can.Message(timestamp=t * 1e-9 if stamped else 0.0, arbitration_id=imu.frame_id,
                              data=data, is_extended_id=False)) for t in times]
    loop, est, _ = make_loop(clock, [FakeBus(clock, frames, record=False)], record=False)
    seen = []
    step = est.step
    est.step = lambda inputs, t_s: (seen.append(float(inputs.t_rx_s[Slot.YAW_RATE])), step(inputs, t_s))[1]
    n_ticks = 45
    loop.run(max_cycles=n_ticks)
    assert loop.t0_ns == t0 and loop.missed == 0 and loop.frames_bad == 0
    deadlines = [t0 + k * P_NS for k in range(1, n_ticks + 1)]
    expected = [(max(t for t in times if t <= d) - t0) * 1e-9 for d in deadlines]
    if not stamped:
        expected[0] = P_NS * 1e-9
    np.testing.assert_allclose(seen, expected, rtol=0, atol=1e-12)
    assert loop.frames_rx == sum(t <= deadlines[-1] for t in times)


# ------------------------------------------------------------------ stale frames

#: A fake clock on a wall-clock epoch: a frame stamped 0.0 is decades old, as it is on a real bus.
WALL_EPOCH_NS = 1_700_000_000 * 1_000_000_000


def test_a_frame_stamped_long_ago_on_a_wall_clock_bus_is_dropped_counted_and_logged(caplog):
    """Stamped frames make the bus a wall-clock one; then a frame stamped 60 s before it arrived,
    and a backlog of 500 such, are dropped undecoded, counted, and logged under the rate limit.
    A frame stamped 0.0 (no stamp) still counts as arrived when read."""
    clock = FakeClock(WALL_EPOCH_NS)
    t0 = clock.t
    imu = DB.get_message_by_name("IMU_Data")

    def frame(t, yaw, stamp_ns):
        data = imu.encode({s.name: 0 for s in imu.signals} | {"YawRate": yaw})
        return t, can.Message(timestamp=stamp_ns * 1e-9, arbitration_id=imu.frame_id, data=data,
                              is_extended_id=False)

    frames = [frame(t0 + 5_000_000 + i * 10_000_000, 1.0, t0 + 5_000_000 + i * 10_000_000) for i in range(60)]
    t_old = t0 + 200_000_000 + 2_000_000
    frames.append(frame(t_old, 50.0, t_old - 60_000_000_000))
    t_backlog = t0 + 300_000_000 + 2_000_000
    frames += [frame(t_backlog, 50.0, t_backlog - 60_000_000_000 - i * 1_000_000) for i in range(500)]
    t_unstamped = t0 + 400_000_000 + 2_000_000
    frames.append(frame(t_unstamped, 20.0, 0))
    frames.sort(key=lambda f: f[0])
    loop, est, _ = make_loop(clock, [FakeBus(clock, frames, record=False)], record=False)
    seen = []
    step = est.step
    est.step = lambda inputs, t_s: (seen.append(float(inputs.value[Slot.YAW_RATE])), step(inputs, t_s))[1]
    with caplog.at_level(logging.WARNING, logger="estimator_rt"):
        loop.run(max_cycles=500)  # 2 s: the rate-limit window after the backlog has passed
    assert loop.frames_stale == 501 and loop.frames_rx == 562 and loop.frames_bad == 0
    assert not np.any(np.isclose(np.degrees(seen), 50.0))  # no stale frame was decoded
    assert np.any(np.isclose(np.degrees(seen), 20.0))  # the unstamped one was
    stale = [r.getMessage() for r in caplog.records if "dropped as stale" in r.getMessage()]
    assert stale[0] == ("frame 0x130 (IMU_Data) stamped 60.0 s ago on a bus whose stamps are on the wall "
                        "clock: dropped as stale (1 since start)")
    assert len(stale) == 4  # BURST lines, then the flush with the count of the rest
    assert stale[-1].endswith("dropped as stale (501 since start) (498 more in 1.0 s not logged: rate limit)")
    assert "frames 562 (0 bad, 501 stale)" in loop.summary()


@pytest.mark.parametrize("stamps", ["relative", "monotonic", "wall"])
def test_virtual_bus_stamps_on_another_clock_count_as_arrived_when_read(stamps):
    """On python-can's virtual interface with the senders' own stamps: relative (from 0) and
    monotonic stamps are another clock's, so the frames count as arrived when read, as before
    stale frames were dropped; only on a wall-clock bus is a frame stamped 60 s ago stale."""
    import dataclasses
    import time

    cfg = dataclasses.replace(CFG, bus=dataclasses.replace(CFG.bus, interface="virtual",
                                                           channel=f"stamps-{stamps}-{os.getpid()}"))
    decoder, encoder = load_codec(cfg)
    est = Estimator(cfg, decoder.timeouts_s, decoder.mapped)
    link = BusLink(cfg.bus, decoder.can_filters)
    link.open()
    loop = Loop(cfg, est, decoder, encoder, link)
    loop.warm_up()
    imu = DB.get_message_by_name("IMU_Data")
    data = imu.encode({s.name: 0 for s in imu.signals} | {"YawRate": 1.0})
    sender = can.Bus(interface="virtual", channel=cfg.bus.channel, preserve_timestamps=stamps != "wall")
    old = can.Bus(interface="virtual", channel=cfg.bus.channel, preserve_timestamps=True)
    try:
        base = {"relative": 0.0, "monotonic": time.monotonic(), "wall": 0.0}[stamps]
        for i in range(5):
            sender.send(can.Message(timestamp=base + 0.01 * i, arbitration_id=imu.frame_id, data=data,
                                    is_extended_id=False))
        if stamps == "wall":
            old.send(can.Message(timestamp=time.time() - 60.0, arbitration_id=imu.frame_id, data=data,
                                 is_extended_id=False))
        loop.run(max_cycles=5)
    finally:
        sender.shutdown()
        old.shutdown()
        link.close()
    assert loop.frames_bad == 0
    assert (loop.frames_rx, loop.frames_stale) == ((6, 1) if stamps == "wall" else (5, 0))
    assert int(est.out[Out.INPUT_VALID]) >> Slot.YAW_RATE & 1  # decoded, and fresh


# ------------------------------------------------------------------ bus failure


def test_bus_failure_closes_reopens_with_backoff_and_resets_inputs():
    cfg = CFG
    clock = FakeClock()
    t_start = clock.t
    imu = DB.get_message_by_name("IMU_Data")
    data = imu.encode({s.name: 0 for s in imu.signals})

    def imu_frames(t_from, t_to):
        return [(t, can.Message(arbitration_id=imu.frame_id, data=data, is_extended_id=False))
                for t in range(t_from, t_to, 10_000_000)]

    t_fail = t_start + 400_000_000
    first = FakeBus(clock, imu_frames(t_start, t_fail), fail_recv_at_ns=t_fail)
    # First reopen (after retry_initial_s = 0.1 s) fails; the second (0.2 s later) works and its
    # frames start at that time (what was sent while closed is lost).
    t_back = t_fail + 300_000_000
    second = FakeBus(clock, imu_frames(t_back, t_start + 3_000_000_000))
    loop, est, opened = make_loop(clock, [first, OSError(errno.ENODEV, "No such device"), second])
    loop.run(max_cycles=750)

    link = loop.link
    assert opened == [first, second] and first.closed and not second.closed
    assert (link.failures, link.reopens, link.errors) == (1, 1, 2)
    assert link.last_fault == BusFault.RECEIVE_FAILED  # the outage's cause, not its failed reopen
    # Nothing was sent while closed: 0.3 s gap between the last frame on one bus and the next.
    assert first.sent[-1][0] < t_fail and second.sent[0][0] >= t_back
    assert second.sent[0][0] - first.sent[-1][0] >= 300_000_000 - P_NS
    # The tick right after the failure saw no input: the state was reset, not left to age.
    i_fail = next(i for i, t in enumerate(est.ticks) if t_start + t * 1e9 > t_fail - P_NS)
    assert est.finite_inputs[i_fail - 2] == 3 and est.finite_inputs[i_fail + 1] == 0
    # After the reopen the status says why, and that the bus is not healthy, for fault_hold_s.
    status = [(t, d) for t, d in decoded(second.sent, "EST_Status")]
    health = [(t, d) for t, d in decoded(second.sent, "EST_Health")]
    assert health[0][1]["BusFault"] == BusFault.RECEIVE_FAILED and health[0][1]["BusErrors"] == 2
    assert not status[0][1]["InputsValid"] & 0x80
    t_fault = t_back  # held from the reopen that ended the outage (before: from the failed reopen)
    hold = int(cfg.bus.fault_hold_s * 1e9)
    for (t, s), (_, h) in zip(status, health, strict=True):
        if t > t_fault + hold:
            assert s["InputsValid"] & 0x81 == 0x81 and h["BusFault"] == 0  # healthy, IMU valid
        else:
            assert not s["InputsValid"] & 0x80 and h["BusFault"] == BusFault.RECEIVE_FAILED
    assert any(t > t_fault + hold for t, _ in status)


# ------------------------------------------------------------------ allocation


def test_steady_state_cycles_do_not_grow_memory():
    clock = FakeClock()
    bus = FakeBus(clock, record=False)
    loop, _est, _ = make_loop(clock, [bus], record=False)
    loop.run(max_cycles=500)  # every code path once: status, housekeeping, ring wrap
    tracemalloc.start()
    try:
        loop._stop = False
        before, _ = tracemalloc.get_traced_memory()
        loop.run(max_cycles=loop.cycles + 3000)
        after, peak = tracemalloc.get_traced_memory()
    finally:
        tracemalloc.stop()
    # 3000 cycles (12 s of loop time): no per-cycle array or object survives its cycle.
    assert after - before < 4096
    assert peak - before < 64 * 1024


class FailingEstimator(TimedEstimator):
    """Raises in the steps listed in ``fail_at`` (tick indices), as a bug in a kernel would."""

    def __init__(self, *args, fail_at=(), **kw):
        self.resets = 0  # Estimator.__init__ may reset already
        super().__init__(*args, **kw)
        self.fail_at = set(fail_at)

    def step(self, inputs, t_s):
        if len(self.ticks) in self.fail_at:
            self.ticks.append(t_s)
            raise FloatingPointError("injected")
        return super().step(inputs, t_s)

    def reset(self):
        self.resets += 1
        super().reset()


def failing_loop(clock, bus, fail_at):
    """A warmed-up Loop over ``bus`` whose estimator raises in the ticks ``fail_at``."""
    decoder, encoder = load_codec(CFG)
    est = FailingEstimator(CFG, decoder, clock, fail_at=fail_at)
    link = BusLink(CFG.bus, decoder.can_filters, opener=lambda _c, _f: bus, clock=clock)
    link.open()
    loop = Loop(CFG, est, decoder, encoder, link, clock=clock)
    loop.warm_up()
    est.ticks.clear()
    return loop, est


def test_an_estimator_exception_is_published_invalid_and_the_loop_goes_on(braking_drive, caplog):
    frames, _ref = braking_drive
    clock = FakeClock(int(round(frames[0].timestamp * 1e9)) - P_NS)
    bus = FakeBus(clock, [(int(round(m.timestamp * 1e9)), m) for m in frames])
    loop, est = failing_loop(clock, bus, (100, 101))
    resets_after_warm_up = est.resets
    with caplog.at_level(logging.ERROR, logger="estimator_rt"):
        loop.run(max_cycles=110)
    assert loop.cycles == 110 and loop.step_failures == 2
    assert est.resets - resets_after_warm_up == 2
    assert sum(r.getMessage().startswith("estimator step failed") for r in caplog.records) == 1  # once
    assert any(r.getMessage() == "sideslip output invalid: the estimator step failed" for r in caplog.records)
    side = [d["SideslipValid"] for _, d in decoded(bus.sent, "EST_Sideslip")]
    assert len(side) == 110  # a frame every cycle, the failed ones included
    assert side[90:100] == [1] * 10 and side[100:102] == [0, 0]  # valid before, invalid when failed
    assert side[-1] == 1  # and valid again after the reset


def test_a_fault_in_the_validity_log_costs_its_lines_not_the_frames(caplog):
    """The validity log runs only when a validity field changes, and its flush on status cycles:
    an exception in it is logged once and counted, and every cycle still sends."""
    clock = FakeClock()
    bus = FakeBus(clock)
    loop, _est = failing_loop(clock, bus, (3, 6))

    def broken(*_args):
        raise KeyError("injected")

    loop.validity_log.changed = broken
    loop.validity_log.flush = broken
    with caplog.at_level(logging.ERROR, logger="estimator_rt"):
        loop.run(max_cycles=10)
    assert loop.cycles == 10 and loop.validity_log_failures >= 1
    assert sum("validity log failed" in r.getMessage() for r in caplog.records) == 1
    assert len(decoded(bus.sent, "EST_Sideslip")) == 10


def test_summary_reports_counter_skips_early_frames_and_values_out_of_range():
    """The decoder counted frames after lost ones and frames sooner than ``min_interval_s``, and
    values outside their DBC range, and nothing reported them (a helper's audit)."""
    from estimator_rt.io.e2e import seal
    from estimator_rt.reliability import with_reference_checks

    cfg = with_reference_checks(CFG)
    clock = FakeClock()
    imu = DB.get_message_by_name("IMU_Data")
    frames = []
    t_ns = clock.t + 5_000_000
    for counter, gap_ms in ((0, 0), (1, 10), (2, 10), (5, 10), (6, 1), (7, 10)):  # lost 3, 4; 6 early
        t_ns += gap_ms * 1_000_000
        data = bytearray(imu.encode({s.name: 0 for s in imu.signals}))
        seal(data, counter)
        msg = can.Message(arbitration_id=imu.frame_id, data=bytes(data), is_extended_id=False)
        frames.append((t_ns, msg))
    loop, _, _ = make_loop(clock, [FakeBus(clock, frames, record=False)], cfg=cfg, record=False)
    loop.run(max_cycles=20)
    assert loop.frames_rx == 6 and loop.frames_bad == 0
    assert "frames 6 (0 bad, 0 stale), 0 values out of range, 1 counter skips, 1 early, bus" in loop.summary()
    plain, _, _ = make_loop(FakeClock(), [FakeBus(FakeClock())], record=False)
    assert "0 values out of range, bus" in plain.summary()  # no E2E checks: no E2E counts
