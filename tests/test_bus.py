"""Tests of estimator_rt.io.bus: opening from config, filters, failure and recovery, fault codes.

Bus behaviour runs on python-can's ``virtual`` interface (this host has no SocketCAN; see
shared/notes/vcan-vm.md). SocketCAN-specific errors (error frames, a full transmit queue) come
from a fake bus that raises what python-can's socketcan interface raises.
"""

from __future__ import annotations

import dataclasses
import errno
import time
from pathlib import Path

import can
import pytest

from estimator_rt.config import BusConfig, load_config
from estimator_rt.errors import BusError
from estimator_rt.io.bus import CAN_ERR_BUSOFF, BusFault, BusLink, frames_needing_fd, open_bus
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
    assert link.last_fault == BusFault.OPEN_FAILED and link.errors == 6 and link.reopens == 1
    clock.t += int(2e9)  # healthy for longer than the hold: the next failure starts at 0.1 s again
    link.bus.rx.append(can.CanOperationError("down"))
    link.recv(0.004)
    assert link._backoff_s == 0.1


def test_error_frames_tx_full_and_send_failures_have_their_own_faults():
    clock = Clock()
    busoff = can.Message(arbitration_id=CAN_ERR_BUSOFF, is_error_frame=True, data=bytes(8))
    other = can.Message(arbitration_id=0x004, is_error_frame=True, data=bytes(8))
    bus = ScriptedBus(rx=[busoff, other],
                      tx=[can.CanOperationError("Transmit buffer full"),
                          can.CanOperationError("Failed to transmit: No buffer space", errno.ENOBUFS),
                          can.CanOperationError("Failed to transmit: Network is down", errno.ENETDOWN)])
    link = BusLink(BusConfig(), opener=lambda *_: bus, clock=clock)
    link.open()
    assert link.recv(0.004) is None and link.fault(clock.t) == BusFault.BUS_OFF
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
