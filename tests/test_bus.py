"""Tests of estimator_rt.io.bus: opening from config, filters, failure and recovery, fault codes.

Bus behaviour runs on python-can's ``virtual`` interface (the development host has no SocketCAN;
the SocketCAN tests run in a qemu guest, tests/test_vcan.py). SocketCAN-specific errors (error
frames, a full transmit queue) come from a fake bus that raises what python-can's socketcan
interface raises.
"""

from __future__ import annotations

import dataclasses
import errno
import logging
import time
from pathlib import Path

import can
import pytest

from estimator_rt.config import BusConfig, load_config
from estimator_rt.errors import BusError
from estimator_rt.io.bus import (
    CAN_ERR_BUSOFF,
    ERROR_FRAMES_PER_RECV,
    BusFault,
    BusLink,
    frames_needing_fd,
    open_bus,
)
from estimator_rt.io.codec import load_codec
from estimator_rt.io.dbc import load_dbcs

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "config" / "default.yaml")


class Clock:
    """Fake monotonic time for the back-off arithmetic."""

    def __init__(self):
        self.t = 10**12

    def now_ns(self):
        return self.t

    def sleep(self, s):
        self.t += int(s * 1e9)


class ScriptedBus:
    """Returns or raises what it is given, one item per recv / send."""

    def __init__(self, rx=(), tx=()):
        self.rx, self.tx = list(rx), list(tx)
        self.closed = False

    def recv(self, timeout):
        item = self.rx.pop(0) if self.rx else None
        if isinstance(item, Exception):
            raise item
        return item

    def send(self, msg, timeout=None):
        item = self.tx.pop(0) if self.tx else None
        if isinstance(item, Exception):
            raise item

    def shutdown(self):
        self.closed = True


def _frame(fid, data=b"\x00" * 8):
    return can.Message(arbitration_id=fid, data=data, is_extended_id=False)


def test_open_bus_installs_filters_for_mapped_ids_only():
    decoder, _ = load_codec(CFG)
    cfg = dataclasses.replace(CFG.bus, interface="virtual", channel="bus-filters")
    bus = open_bus(cfg, decoder.can_filters)
    peer = can.Bus(interface="virtual", channel="bus-filters")
    try:
        peer.send(_frame(0x7FF))           # not in the signal map
        peer.send(_frame(0x130))           # IMU_Data
        peer.send(can.Message(arbitration_id=0x130, data=bytes(8), is_extended_id=True))  # 29-bit 0x130
        got = [bus.recv(0.2) for _ in range(2)]
        assert [(m.arbitration_id, m.is_extended_id) for m in got if m] == [(0x130, False)]
        assert {f["can_id"] for f in decoder.can_filters} == set(decoder.frame_ids)
    finally:
        bus.shutdown()
        peer.shutdown()


@pytest.mark.parametrize("interface, channel", [("no_such_interface", "x"), ("socketcan", "can97")])
def test_a_bus_that_does_not_open_is_one_bus_error(interface, channel):
    with pytest.raises(BusError) as ei:
        open_bus(BusConfig(interface=interface, channel=channel))
    msg = str(ei.value)
    assert msg.startswith(f"cannot open CAN bus {interface}:{channel}: ") and "\n" not in msg
    assert ei.value.__cause__ is not None


def test_virtual_bus_failure_is_retried_and_recovers():
    cfg = BusConfig(interface="virtual", channel="bus-recover", retry_initial_s=0.05, fault_hold_s=0.3)
    link = BusLink(cfg)
    link.open()
    peer = can.Bus(interface="virtual", channel="bus-recover")
    try:
        peer.send(_frame(0x130, b"\x01" * 8))
        assert link.recv(1.0).data == bytearray(b"\x01" * 8)
        assert link.healthy(time.monotonic_ns())
        link.bus.shutdown()  # the interface goes away under the loop
        t0 = time.monotonic()  # before the failure, so the back-off is a lower bound on the wait
        assert link.recv(0.01) is None
        assert not link.is_open and link.failures == 1 and link.last_fault == BusFault.RECEIVE_FAILED
        assert not link.send(_frame(0x300))  # nothing is sent while closed
        while not link.is_open and time.monotonic() - t0 < 2.0:
            assert link.recv(0.01) is None
        waited = time.monotonic() - t0
        assert link.is_open and link.reopens == 1 and cfg.retry_initial_s <= waited < 1.0
        assert not link.healthy(time.monotonic_ns())  # the fault is held
        peer.send(_frame(0x130, b"\x02" * 8))
        assert link.recv(1.0).data == bytearray(b"\x02" * 8)
        assert link.send(_frame(0x300, b"\x03" * 8)) and peer.recv(1.0).data == bytearray(b"\x03" * 8)
        time.sleep(0.35)
        assert link.healthy(time.monotonic_ns()) and link.fault(time.monotonic_ns()) == BusFault.NONE
        assert link.errors == 1
    finally:
        link.close()
        peer.shutdown()


def test_reopen_back_off_doubles_to_the_limit_then_resets():
    clock = Clock()
    cfg = BusConfig(retry_initial_s=0.1, retry_max_s=0.5, fault_hold_s=1.0)
    attempts = []
    buses = [ScriptedBus(rx=[can.CanOperationError("down")])]

    def opener(_cfg, _filters):
        attempts.append(clock.t)
        if len(attempts) in (1, 7):
            return buses.pop(0) if buses else ScriptedBus()
        raise BusError("cannot open CAN bus virtual:x: gone")

    link = BusLink(cfg, opener=opener, clock=clock)
    link.open()
    link.recv(0.004)  # fails: closed, first retry after 0.1 s
    t_fail = clock.t
    while not link.is_open:
        link.recv(0.004)
    waits = [round((b - a) / 1e9, 3) for a, b in zip([t_fail, *attempts[1:]], attempts[1:], strict=False)]
    # 0.1, then doubled after each failed reopen (0.2, 0.4) and capped at 0.5.
    assert waits == [0.1, 0.2, 0.4, 0.5, 0.5, 0.5]
    # the outage's cause is held after the reopen, not the reopens that failed
    assert link.last_fault == BusFault.RECEIVE_FAILED and link.errors == 6 and link.reopens == 1
    clock.t += int(2e9)  # healthy for longer than the hold: the next failure starts at 0.1 s again
    link.bus.rx.append(can.CanOperationError("down"))
    link.recv(0.004)
    assert link._backoff_s == 0.1


def test_error_frames_tx_full_and_send_failures_have_their_own_faults():
    clock = Clock()
    busoff = can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8))
    other = can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes(8))
    bus = ScriptedBus(rx=[busoff],
                      tx=[can.CanOperationError("Transmit buffer full"),
                          can.CanOperationError("Failed to transmit: No buffer space", errno.ENOBUFS),
                          can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN)])
    link = BusLink(BusConfig(), opener=lambda *_: bus, clock=clock)
    link.open()
    assert link.recv(0.004) is None and link.fault(clock.t) == BusFault.BUS_OFF
    bus.rx.append(other)
    assert link.recv(0.004) is None and link.last_fault == BusFault.ERROR_FRAME
    assert link.is_open and link.errors == 2  # the kernel restarts a bus-off controller itself
    assert not link.send(_frame(0x300)) and link.last_fault == BusFault.TX_QUEUE_FULL and link.is_open
    assert not link.send(_frame(0x300)) and link.last_fault == BusFault.TX_QUEUE_FULL and link.is_open
    assert not link.send(_frame(0x300)) and link.last_fault == BusFault.SEND_FAILED
    assert not link.is_open and bus.closed and link.failures == 1 and link.errors == 5
    clock.t += int(2e9)
    assert link.fault(clock.t) == BusFault.NONE and not link.healthy(clock.t)  # closed is not healthy


def test_frames_needing_fd(tmp_path):
    dbc = tmp_path / "fd.dbc"
    dbc.write_text('VERSION ""\n\nBS_:\n\nBU_: A\n\n'
                   'BO_ 291 Big: 64 A\n SG_ Wide : 0|16@1+ (1,0) [0|0] "" A\n\n'
                   'BA_DEF_ BO_ "VFrameFormat" ENUM "StandardCAN","ExtendedCAN","reserved","reserved",'
                   '"reserved","reserved","reserved","reserved","reserved","reserved","reserved","reserved",'
                   '"reserved","reserved","StandardCAN_FD","ExtendedCAN_FD";\n'
                   'BA_ "VFrameFormat" BO_ 291 14;\n', encoding="utf-8")
    cfg = dataclasses.replace(CFG, dbc=(*CFG.dbc, dbc))
    cfg = dataclasses.replace(cfg, signals={**CFG.signals, "yaw_rate": dataclasses.replace(
        CFG.signals["yaw_rate"], message="Big", signal="Wide")})
    dbcs = load_dbcs(cfg.dbc)
    _, encoder = load_codec(CFG)
    assert frames_needing_fd(cfg, dbcs, encoder.frames) == ["Big"]
    assert frames_needing_fd(CFG, load_dbcs(CFG.dbc), encoder.frames) == []


def test_error_frames_do_not_end_the_drain_of_the_frames_behind_them():
    """An error frame used to read as "nothing queued", so the loop's drain stopped at each one and
    under an error storm (3 per 4 ms against IMU frames every 10 ms) the backlog grew by ~570 frames
    a second and the inputs timed out (a reviewing helper's experiment). Now recv reads past them."""
    clock = Clock()
    err = can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes(8))
    data = _frame(0x130)
    bus = ScriptedBus(rx=[err, err, err, data, *[err] * (ERROR_FRAMES_PER_RECV + 1)])
    link = BusLink(BusConfig(), opener=lambda *_: bus, clock=clock)
    link.open()
    assert link.recv(0.0) is data and link.errors == 3
    # A storm longer than one recv reads gives the loop its tick back, and the rest comes next call.
    assert link.recv(0.0) is None and link.errors == 3 + ERROR_FRAMES_PER_RECV
    assert link.recv(0.0) is None and link.errors == 4 + ERROR_FRAMES_PER_RECV and link.is_open


def test_each_kind_of_fault_is_logged_once_however_they_interleave(caplog):
    """Error frames every cycle with every send refused (no ACK) alternated the held fault between
    ERROR_FRAME and TX_QUEUE_FULL and logged two warnings per cycle, 500 in a second."""
    clock = Clock()
    err = can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes(8))
    full = can.CanOperationError("Failed to transmit: No buffer space", errno.ENOBUFS)
    bus = ScriptedBus(rx=[err] * 250, tx=[full] * 250)
    link = BusLink(BusConfig(fault_hold_s=1.0), opener=lambda *_: bus, clock=clock)
    link.open()
    with caplog.at_level(logging.WARNING, logger="estimator_rt.io.bus"):
        for _ in range(250):
            link.recv(0.0)
            link.send(_frame(0x300))
            clock.t += 4_000_000
    assert [r.getMessage().split(": ")[1] for r in caplog.records] == ["error_frame", "tx_queue_full"]
    assert link.errors == 500


def _through_an_outage(clock, cfg, back):
    """A link whose bus fails its first receive and whose next four reopens fail (ENODEV), then
    reopens on ``back``; returns it, open, and the time of the failure."""
    items = [ScriptedBus(rx=[can.CanOperationError("down")]), *[OSError(errno.ENODEV, "No such device")] * 4,
             back]

    def opener(_cfg, _filters):
        item = items.pop(0)
        if isinstance(item, Exception):
            raise item
        return item

    link = BusLink(cfg, opener=opener, clock=clock)
    link.open()
    link.recv(0.004)
    t_fail = clock.t
    while not link.is_open:
        link.recv(0.004)
    return link, t_fail


def test_the_outage_fault_is_held_after_a_reopen_however_long_it_lasted():
    """The hold used to run from the last fault, and nothing is sent while closed, so after an
    outage longer than fault_hold_s the first status frame read BusFault 0 and bit 7 healthy."""
    clock = Clock()
    cfg = BusConfig(retry_initial_s=0.1, retry_max_s=5.0, fault_hold_s=1.0)
    link, t_fail = _through_an_outage(clock, cfg, ScriptedBus())
    assert clock.t - t_fail > 1.5e9  # 0.1 + 0.2 + 0.4 + 0.8 + 1.6 s of back-off
    assert link.fault(clock.t) == BusFault.RECEIVE_FAILED and not link.healthy(clock.t)
    clock.t += int(1.01e9)
    assert link.healthy(clock.t)


def test_an_interface_that_is_down_backs_off_to_the_limit():
    """A down SocketCAN interface binds, then fails its first send: the back-off used to reset to
    retry_initial_s once it outgrew the hold, churning 0.1 → 1.6 → 0.1 s."""
    clock = Clock()
    cfg = BusConfig(retry_initial_s=0.1, retry_max_s=5.0, fault_hold_s=1.0)
    down = can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN)
    link = BusLink(cfg, opener=lambda *_: ScriptedBus(tx=[down]), clock=clock)
    link.open()
    backoffs = []
    for _ in range(10):
        link.send(_frame(0x300))
        backoffs.append(link._backoff_s)
        while not link.is_open:
            link.recv(0.004)
    assert backoffs == [0.1, 0.2, 0.4, 0.8, 1.6, 3.2, 5.0, 5.0, 5.0, 5.0]


@pytest.mark.parametrize("cause, starts", [(OSError(errno.ENODEV, "No such device"), True),
                                           (OSError(errno.EAFNOSUPPORT, "no AF_CAN yet"), True),
                                           (can.CanInitializationError("adapter not found"), True),
                                           (can.CanInterfaceNotImplementedError("unknown interface"), False),
                                           (OSError("pcanbasic library not found."), False)])
def test_a_service_starts_without_an_interface_that_is_not_there_yet(cause, starts):
    """A can0 that comes up after the service (a USB adapter, a late driver) made the first open
    raise, exit 1, and systemd's start limit give up; now it starts closed and retries. A config
    error (an interface python-can does not know) still refuses to start."""
    clock = Clock()
    tries = []

    def opener(_cfg, _filters):
        tries.append(clock.t)
        if len(tries) == 1:
            raise BusError("cannot open CAN bus socketcan:can0: ...") from cause
        return ScriptedBus()

    link = BusLink(BusConfig(retry_initial_s=0.1), opener=opener, clock=clock)
    if not starts:
        with pytest.raises(BusError):
            link.open(retry_if_absent=True)
        return
    link.open(retry_if_absent=True)
    assert not link.is_open and link.last_fault == BusFault.OPEN_FAILED
    while not link.is_open:
        link.recv(0.004)
    assert tries[1] - tries[0] == pytest.approx(0.1e9, abs=5e6)
    tries.clear()
    with pytest.raises(BusError):  # without retry_if_absent (tests, tools) a first failure still raises
        BusLink(BusConfig(), opener=opener, clock=clock).open()


def test_a_new_outage_after_a_healthy_spell_starts_at_the_initial_back_off():
    """The back-off was never reset after a reopen, and any fault held within the hold (a full
    transmit queue, an error frame) counted as the same outage: a failure ten minutes after the
    last outage waited 5 s instead of 0.1 s (a helper's review)."""
    clock = Clock()
    cfg = BusConfig(retry_initial_s=0.1, retry_max_s=0.5, fault_hold_s=1.0)
    full = can.CanOperationError("Failed to transmit: No buffer space", errno.ENOBUFS)
    down = can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN)
    link, _ = _through_an_outage(clock, cfg, ScriptedBus(tx=[full, down]))
    assert link._backoff_s == 0.5
    clock.t += int(600e9)
    assert not link.send(_frame(0x300)) and link.is_open  # a full queue, held for a second
    clock.t += int(0.2e9)
    assert not link.send(_frame(0x300)) and not link.is_open
    assert link._backoff_s == 0.1


def test_the_service_reopens_in_a_thread_of_its_own():
    """A reopen ran in the loop thread, so an interface that blocks while it opens (python-can's
    slcan sleeps 2 s) stopped the loop and its watchdog pings, and systemd killed the service (a
    reviewing helper's finding). With background_open, recv returns at once while a thread opens,
    waits out its timeout instead of spinning, and takes the bus over when the thread is done; a
    failed background open backs off as one in the loop thread does."""
    import threading

    clock = Clock()
    release = threading.Event()
    results = [OSError(errno.ENODEV, "gone"), ScriptedBus()]

    def slow_opener(_cfg, _filters):
        assert release.wait(5.0)
        item = results.pop(0)
        if isinstance(item, Exception):
            raise item
        return item

    link = BusLink(BusConfig(retry_initial_s=0.1, retry_max_s=5.0), opener=lambda *_: ScriptedBus(
        rx=[can.CanOperationError("down")]), clock=clock, background_open=True)
    link.open()
    link._opener = slow_opener
    link.recv(0.004)  # fails: closed, first retry after 0.1 s
    clock.t += int(0.1e9)
    assert link.recv(0.004) is None and link._opening is not None  # the thread is opening
    t0 = clock.t
    assert link.recv(0.004) is None and clock.t - t0 == 4_000_000  # waited out its timeout
    release.set()
    link._opening.join(5.0)
    assert link.recv(0.004) is None and not link.is_open and link.last_fault == BusFault.OPEN_FAILED
    assert link._backoff_s == 0.2
    clock.t += int(0.2e9)
    link.recv(0.004)  # the second thread opens at once (released)
    link._opening.join(5.0)
    link.recv(0.004)
    assert link.is_open and link.reopens == 1 and link.last_fault == BusFault.RECEIVE_FAILED


def test_the_service_shuts_a_failed_bus_down_in_a_thread_of_its_own():
    """A failed bus was shut down in the loop thread, so a driver whose port hangs in shutdown
    held up the loop once per outage. With background_open the loop goes on at once; the reopen
    waits for that shutdown (a driver that shuts down a channel, not an instance, would close the
    reopened bus otherwise; a reviewing helper's finding), and close() waits for the shutdowns."""
    import threading

    release = threading.Event()
    events = []

    class HangingBus(ScriptedBus):
        def shutdown(self):
            assert release.wait(5.0)
            events.append(("shut", self))

    def opener(*_):
        bus = HangingBus(rx=[can.CanOperationError("down")])
        events.append(("open", bus))
        return bus

    clock = Clock()
    link = BusLink(BusConfig(retry_initial_s=0.1, retry_max_s=5.0), opener=opener, clock=clock,
                   background_open=True)
    link.open()
    first = link.bus
    t0 = time.monotonic()
    assert link.recv(0.004) is None and not link.is_open and link.failures == 1
    assert time.monotonic() - t0 < 1.0  # the loop did not wait for the hanging shutdown
    clock.t += int(0.1e9)
    link.recv(0.004)  # starts the reopen thread, which waits for the shutdown
    time.sleep(0.2)
    link.recv(0.004)
    assert not link.is_open and [e for e, _ in events] == ["open"]  # not reopened under it
    release.set()
    link._opening.join(5.0)
    link.recv(0.004)
    assert link.is_open and link.reopens == 1
    assert events[:3] == [("open", first), ("shut", first), ("open", link.bus)]
    link.close()
    assert events[-1] == ("shut", events[2][1])
    assert not any(t.name == "bus-close" for t in threading.enumerate())


def test_close_waits_for_hanging_shutdowns_once_for_all_of_them(monkeypatch, caplog):
    """Shutdowns that hang on every outage piled up, and close() gave each its own wait."""
    import threading

    import estimator_rt.io.bus as busmod

    monkeypatch.setattr(busmod, "CLOSE_WAIT_S", 0.2)
    release = threading.Event()

    class HangingBus(ScriptedBus):
        def shutdown(self):
            release.wait(5.0)

    link = BusLink(BusConfig(), opener=lambda *_: HangingBus(), clock=Clock(), background_open=True)
    for _ in range(4):
        link.bus = HangingBus(rx=[can.CanOperationError("down")])
        link.recv(0.004)
    assert len(link._closing) == 4
    assert any("still hangs (3 thread(s))" in r.getMessage() for r in caplog.records)
    t0 = time.monotonic()
    with caplog.at_level(logging.WARNING):
        link.close()
    assert time.monotonic() - t0 < 0.6
    assert "a failed bus's shutdown still hangs after 0.2 s; leaving it" in caplog.text
    release.set()


def test_a_driver_error_in_shutdown_is_one_log_line(caplog):
    class BrokenBus(ScriptedBus):
        def shutdown(self):
            raise RuntimeError("driver says no")

    link = BusLink(BusConfig(), opener=lambda *_: BrokenBus(rx=[can.CanOperationError("down")]),
                   clock=Clock())
    link.open()
    assert link.recv(0.004) is None and not link.is_open
    assert "bus shutdown failed: RuntimeError: driver says no" in caplog.text


def test_without_background_open_a_failed_bus_is_shut_down_at_once():
    bus = ScriptedBus(rx=[can.CanOperationError("down")])
    link = BusLink(BusConfig(), opener=lambda *_: bus, clock=Clock())
    link.open()
    link.recv(0.004)
    assert bus.closed and not link.is_open
