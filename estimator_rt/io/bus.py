"""CAN bus of the live loop: open any python-can interface from the config, and keep it open.

``open_bus`` is the one place that calls ``can.Bus``. It installs receive filters for the mapped
frame IDs only (kernel filters on SocketCAN, python-can's software filters on ``virtual``) and
turns every way of failing to open into one ``BusError``.

``BusLink`` is what the loop holds. Its ``recv`` and ``send`` never raise: a failed receive or a
failed send (other than a full transmit queue) closes the bus, counts the error and records its
``BusFault``; the bus is then reopened from inside ``recv`` with exponential back-off
(``bus.retry_initial_s`` doubling to ``bus.retry_max_s``). The service reopens in a thread of its
own (``background_open``), so that an interface that blocks while it opens (python-can's slcan
sleeps 2 s) holds up neither the loop nor its watchdog pings; ``recv`` takes the bus over once
that thread is done. For the same reason it shuts a failed bus down in a thread too (a driver
whose port hangs can block there as well). A reopen waits for that shutdown first (up to
``CLOSE_WAIT_S``): some drivers shut down a channel, not an instance (PCAN uninitialises its
channel handle, slcan writes ``C`` to the serial port), so a late shutdown would close the
reopened bus. ``close`` at the end waits for those threads, ``CLOSE_WAIT_S`` for all of them.
While it is closed nothing is sent. SocketCAN error frames (python-can delivers them unless
``ignore_rx_error_frames``) are counted; bus-off is reported but not reopened for, because the
kernel restarts the controller itself (``ip link set can0 type can restart-ms 100``).

A fault is *held* for ``bus.fault_hold_s`` after its newest occurrence, and after the reopen that
ends an outage: while held the bus is reported unhealthy (EST_Status.InputsValid bit 7 = 0) and
EST_Health.BusFault says why. Each kind of fault is logged when it starts, not per occurrence:
again only after ``fault_hold_s`` without it, however other kinds interleave with it.

The back-off grows while the bus keeps failing: a reopen that fails, or a bus that fails again
within ``bus.retry_max_s`` of being reopened (an interface that is down binds, then fails its
first send), doubles it; any other failure starts again at ``retry_initial_s``.
"""

from __future__ import annotations

import errno
import logging
import threading
import time
from collections.abc import Callable, Sequence
from enum import IntEnum

import can

from ..clock import SYSTEM_CLOCK
from ..config import BusConfig, Config
from ..errors import BusError
from .dbc import MessageLookupError, find_message

log = logging.getLogger(__name__)

#: Error class bit of a SocketCAN error frame's ID for bus-off (linux/can/error.h).
CAN_ERR_BUSOFF = 0x00000040
#: Classic CAN payload limit; longer frames need CAN FD.
CLASSIC_MAX_DLC = 8
#: errno of a send refused because the transmit queue is full: transient, the socket is fine.
_TX_FULL_ERRNOS = frozenset({errno.ENOBUFS, errno.EAGAIN})
#: What python-can raises on failure, plus what a driver may leak through it.
_BUS_EXCEPTIONS = (can.CanError, OSError, ValueError)
#: What opening raises for an interface that is not there (yet): a missing can0 (ENODEV), one
#: that is down, a CAN protocol module not loaded yet (EAFNOSUPPORT), an adapter not plugged in
#: (python-can's initialisation and operation errors). Anything else is the installation or the
#: config: an unknown interface name, a missing driver package, or an OSError without an errno
#: (python-can's "pcanbasic library not found").
_ABSENT_ERRNOS = frozenset({errno.ENODEV, errno.ENXIO, errno.ENOENT, errno.ENETDOWN, errno.EAFNOSUPPORT,
                            errno.EBUSY})
_ABSENT_EXCEPTIONS = (can.CanInitializationError, can.CanOperationError)
#: Error frames read in one ``recv`` before it gives the loop back its tick (an error storm).
ERROR_FRAMES_PER_RECV = 1000
#: [s] How long ``close`` waits for a reopen in flight, to shut down what it brings, and then
#: for the shutdowns of failed buses still running (all of them together); and how long a
#: reopen waits for those shutdowns before it opens anyway.
CLOSE_WAIT_S = 3.0


class BusFault(IntEnum):
    """Why the bus is not healthy; the values of EST_Health.BusFault (VAL_ table in the DBC)."""

    NONE = 0
    OPEN_FAILED = 1       #: (re)opening the interface failed
    RECEIVE_FAILED = 2    #: a receive raised (interface down, socket error): bus closed, reopened
    SEND_FAILED = 3       #: a send raised for another reason than a full queue: closed, reopened
    TX_QUEUE_FULL = 4     #: the transmit queue was full (no ACK on the bus, or bus overload)
    ERROR_FRAME = 5       #: the controller reported an error frame
    BUS_OFF = 6           #: the controller went bus-off (error frame with CAN_ERR_BUSOFF)


def open_bus(cfg: BusConfig, can_filters: Sequence[dict] | None = None) -> can.BusABC:
    """Open the configured python-can bus with receive filters.

    Parameters
    ----------
    cfg : BusConfig
        ``interface`` and ``channel`` as python-can names them (``socketcan``/``can0``,
        ``virtual``/any name); ``bitrate`` for interfaces that set it themselves (SocketCAN takes
        it from ``ip link``); ``fd`` enables CAN FD frames.
    can_filters : sequence of dict, optional
        python-can filters (``InputDecoder.can_filters``); None or empty receives everything.

    Raises
    ------
    BusError
        One line naming the interface and channel and python-can's reason.
    """
    kwargs: dict = {
        "interface": cfg.interface,
        "channel": cfg.channel,
        "can_filters": list(can_filters) if can_filters else None,
        "receive_own_messages": False,
    }
    if cfg.fd:
        kwargs["fd"] = True
    if cfg.interface != "socketcan":
        kwargs["bitrate"] = cfg.bitrate
    try:
        return can.Bus(**kwargs)
    except (*_BUS_EXCEPTIONS, ImportError, TypeError) as exc:
        raise BusError(f"cannot open CAN bus {cfg.interface}:{cfg.channel}: {exc}") from exc


def _shut_down(bus: can.BusABC) -> None:
    try:
        bus.shutdown()
    except _BUS_EXCEPTIONS as exc:
        log.debug("bus shutdown: %s", exc)
    except Exception as exc:  # a driver's own error: the bus is gone either way, say so in one line
        log.warning("bus shutdown failed: %s: %s", type(exc).__name__, exc)


def _join_all(threads: Sequence[threading.Thread], timeout_s: float) -> bool:
    """Wait for ``threads`` within one ``timeout_s`` for all of them; True if all are done."""
    deadline = time.monotonic() + timeout_s
    for thread in threads:
        thread.join(max(deadline - time.monotonic(), 0.0))
    return not any(t.is_alive() for t in threads)


def frames_needing_fd(cfg: Config, dbcs, output_frames) -> list[str]:
    """Names of the mapped input messages and IDs of the output frames longer than 8 bytes.

    Parameters
    ----------
    cfg : Config
    dbcs : sequence of LoadedDbc
        The parsed DBCs (``InputDecoder.dbcs``).
    output_frames : sequence of (int, ndarray)
        ``OutputEncoder.frames``.
    """
    long = []
    for scfg in cfg.signals.values():
        try:
            _dbc, msg = find_message(dbcs, scfg.message, scfg.dbc)
        except MessageLookupError:
            continue  # the decoder has already reported it
        if msg.length > CLASSIC_MAX_DLC and msg.name not in long:
            long.append(msg.name)
    long += [f"0x{fid:X}" for fid, payload in output_frames if payload.size > CLASSIC_MAX_DLC]
    return long


def _absent(exc: BaseException | None) -> bool:
    """Whether opening failed because the interface is not there (yet): ``_ABSENT_ERRNOS``."""
    if isinstance(exc, _ABSENT_EXCEPTIONS):
        return True
    return isinstance(exc, OSError) and exc.errno in _ABSENT_ERRNOS


def _error_code(exc: BaseException) -> int | None:
    code = getattr(exc, "error_code", None)
    return code if code is not None else getattr(exc, "errno", None)


class BusLink:
    """An open bus for the loop thread: receive and send never raise, failures reopen it.

    Parameters
    ----------
    cfg : BusConfig
    can_filters : sequence of dict, optional
        Reinstalled on every reopen.
    opener : callable (BusConfig, filters) -> can.BusABC, optional
        ``open_bus`` by default; tests inject failing or fake buses.
    clock : optional
        ``now_ns`` and ``sleep`` (``clock.SystemClock``); shared with the loop.
    background_open : bool, optional
        Reopen in a thread of its own (the service); False: in the caller's (tests, tools).

    Attributes
    ----------
    bus : can.BusABC or None
        The open bus; None while closed after a failure.
    errors : int
        Bus errors since start: failed receives, sends and reopens, full transmit queues, error
        frames.
    failures : int
        Times the bus was closed because of an error (a loop resets its inputs on a change).
    reopens : int
        Successful reopens.
    last_fault : BusFault
        The newest fault since start (``fault(now)`` applies the hold time).
    """

    def __init__(self, cfg: BusConfig, can_filters: Sequence[dict] | None = None, *,
                 opener: Callable[[BusConfig, Sequence[dict] | None], can.BusABC] = open_bus,
                 clock=SYSTEM_CLOCK, background_open: bool = False):
        self.cfg = cfg
        self._filters = list(can_filters) if can_filters else None
        self._opener = opener
        self._clock = clock
        self._hold_ns = int(round(cfg.fault_hold_s * 1e9))
        self.bus: can.BusABC | None = None
        self.errors = 0
        self.failures = 0
        self.reopens = 0
        self.last_fault = BusFault.NONE
        self._fault_ns: int | None = None
        #: Per BusFault, its newest occurrence [ns] (None: never): each kind is logged on its own.
        self._kind_ns: list[int | None] = [None] * len(BusFault)
        self._backoff_s = cfg.retry_initial_s
        self._retry_ns = 0
        self._down_since_ns = 0
        self._reopened_ns: int | None = None
        #: The fault that began the current outage, held again from the reopen that ends it.
        self._outage_fault = BusFault.NONE
        self._background = background_open
        self._opening: threading.Thread | None = None
        #: What the opening thread got: (bus, None) or (None, exception).
        self._opened: tuple | None = None
        #: Threads shutting failed buses down (background_open), until they are done.
        self._closing: list[threading.Thread] = []

    # ------------------------------------------------------------------ state
    @property
    def is_open(self) -> bool:
        return self.bus is not None

    def fault(self, now_ns: int) -> BusFault:
        """The newest fault while it is held (younger than ``fault_hold_s``), else NONE."""
        if self._fault_ns is not None and now_ns - self._fault_ns <= self._hold_ns:
            return self.last_fault
        return BusFault.NONE

    def healthy(self, now_ns: int) -> bool:
        """Open and no fault held."""
        return self.bus is not None and self.fault(now_ns) == BusFault.NONE

    # ------------------------------------------------------------------ open / close
    def open(self, *, retry_if_absent: bool = False) -> None:
        """First open; unlike a reopen, a failure here is raised, except, with ``retry_if_absent``,
        an interface that is not there (yet): then the bus stays closed and ``recv`` reopens it
        with back-off, as after a failure (a service started before its adapter).

        Raises
        ------
        BusError
        """
        try:
            self.bus = self._opener(self.cfg, self._filters)
        except (BusError, OSError, *_ABSENT_EXCEPTIONS) as exc:
            cause = exc.__cause__ if isinstance(exc, BusError) else exc
            if not (retry_if_absent and _absent(cause)):
                raise
            self._outage_fault = BusFault.OPEN_FAILED
            self._schedule_retry(grow=False)
            self._record(BusFault.OPEN_FAILED, exc,
                         f"; starting without it, next try in {self._backoff_s:.2f} s")
            self._down_since_ns = self._clock.now_ns()
            return
        log.info("bus %s:%s open, %s receive filter(s)", self.cfg.interface, self.cfg.channel,
                 len(self._filters) if self._filters else "no")

    def close(self) -> None:
        """Shut the bus down (idempotent), and one a reopen still in flight brings (its thread is
        given ``CLOSE_WAIT_S``)."""
        opening, self._opening = self._opening, None
        if opening is not None:
            opening.join(CLOSE_WAIT_S)
            late = self._opened[0] if self._opened is not None else None
            if late is not None:
                _shut_down(late)
        bus, self.bus = self.bus, None
        if bus is not None:
            _shut_down(bus)
        closing, self._closing = self._closing, []
        if not _join_all(closing, CLOSE_WAIT_S):
            log.warning("bus %s:%s: a failed bus's shutdown still hangs after %.1f s; leaving it",
                        self.cfg.interface, self.cfg.channel, CLOSE_WAIT_S)

    def _discard(self, bus: can.BusABC) -> None:
        """Shut down a bus that failed: in a thread of its own with ``background_open``."""
        if not self._background:
            _shut_down(bus)
            return
        self._closing = [t for t in self._closing if t.is_alive()]
        if self._closing:
            log.warning("bus %s:%s: the shutdown after the previous failure still hangs (%d thread(s))",
                        self.cfg.interface, self.cfg.channel, len(self._closing))
        thread = threading.Thread(target=_shut_down, args=(bus,), name="bus-close", daemon=True)
        thread.start()
        self._closing.append(thread)

    def _record(self, fault: BusFault, exc: object, then: str = "") -> None:
        now = self._clock.now_ns()
        self.errors += 1
        seen = self._kind_ns[fault]
        if seen is None or now - seen > self._hold_ns:
            log.warning("bus %s:%s: %s: %s%s", self.cfg.interface, self.cfg.channel, fault.name.lower(),
                        exc, then)
        self._kind_ns[fault] = now
        self.last_fault = fault
        self._fault_ns = now

    def _schedule_retry(self, grow: bool) -> None:
        initial, top = self.cfg.retry_initial_s, self.cfg.retry_max_s
        self._backoff_s = min(2.0 * self._backoff_s, top) if grow else initial
        self._retry_ns = self._clock.now_ns() + int(self._backoff_s * 1e9)

    def _fail(self, fault: BusFault, exc: object) -> None:
        now = self._clock.now_ns()
        # The same outage while the bus failed soon after the reopen that ended one (module docstring).
        recent = self._reopened_ns is not None and now - self._reopened_ns <= int(self.cfg.retry_max_s * 1e9)
        self._schedule_retry(grow=recent)
        self._outage_fault = fault
        self._record(fault, exc, f"; bus closed, reopening in {self._backoff_s:.2f} s")
        bus, self.bus = self.bus, None
        if bus is not None:
            self._discard(bus)
        self.failures += 1
        self._down_since_ns = self._clock.now_ns()

    def _open_in_background(self, closing: tuple[threading.Thread, ...]) -> None:
        if not _join_all(closing, CLOSE_WAIT_S):
            log.warning("bus %s:%s: reopening while the failed bus's shutdown still hangs",
                        self.cfg.interface, self.cfg.channel)
        try:
            self._opened = (self._opener(self.cfg, self._filters), None)
        except Exception as exc:  # whatever it is, the loop thread reports it
            self._opened = (None, exc)

    def _try_reopen(self) -> None:
        if self._background:
            if self._opening is None:
                self._opened = None
                self._opening = threading.Thread(target=self._open_in_background, name="bus-reopen",
                                                 args=(tuple(self._closing),), daemon=True)
                self._opening.start()
                return
            if self._opening.is_alive():
                return
            self._opening = None
            bus, exc = self._opened
        else:
            try:
                bus, exc = self._opener(self.cfg, self._filters), None
            except (BusError, *_BUS_EXCEPTIONS) as caught:
                bus, exc = None, caught
        if exc is not None:
            self._schedule_retry(grow=True)
            self._record(BusFault.OPEN_FAILED, exc, f"; next try in {self._backoff_s:.2f} s")
            return
        self.bus = bus
        self.reopens += 1
        now = self._clock.now_ns()
        self._reopened_ns = now
        # The outage's cause is held from here, so that a reader of the status frames, which are
        # not sent while the bus is closed, sees why the inputs were reset (not the failed reopens).
        self.last_fault = self._outage_fault
        self._fault_ns = now
        down_s = (now - self._down_since_ns) * 1e-9
        log.warning("bus %s:%s reopened after %.2f s down", self.cfg.interface, self.cfg.channel, down_s)

    # ------------------------------------------------------------------ per frame
    def recv(self, timeout_s: float) -> can.Message | None:
        """Next frame within ``timeout_s``, or None (timeout, failure, bus closed, or
        ``ERROR_FRAMES_PER_RECV`` error frames in a row). Error frames are counted and skipped.

        While the bus is closed this waits out the timeout, reopening first when the back-off
        has expired, so the caller's deadline arithmetic is the same either way.
        """
        bus = self.bus
        if bus is None:
            now = self._clock.now_ns()
            if now >= self._retry_ns or self._opening is not None:
                self._try_reopen()
                if self.bus is not None:
                    return None
            # While a thread opens the bus, wait out the timeout: the loop would spin on it otherwise.
            wait_s = timeout_s if self._opening is not None else \
                min(timeout_s, max(self._retry_ns - self._clock.now_ns(), 0) * 1e-9)
            if wait_s > 0.0:
                self._clock.sleep(wait_s)
            return None
        # An error frame is no frame of the traffic: read on past it, within the same timeout,
        # so that a storm of them does not end the loop's drain of the frames behind them.
        end_ns = self._clock.now_ns() + int(timeout_s * 1e9) if timeout_s > 0.0 else 0
        for _ in range(ERROR_FRAMES_PER_RECV):
            try:
                msg = bus.recv(timeout_s)
            except _BUS_EXCEPTIONS as exc:
                self._fail(BusFault.RECEIVE_FAILED, exc)
                return None
            if msg is None or not msg.is_error_frame:
                return msg
            busoff = msg.arbitration_id & CAN_ERR_BUSOFF
            self._record(BusFault.BUS_OFF if busoff else BusFault.ERROR_FRAME,
                         f"error frame 0x{msg.arbitration_id:X} {msg.data.hex()}")
            if timeout_s > 0.0:
                timeout_s = max(end_ns - self._clock.now_ns(), 0) * 1e-9
        return None

    def send(self, msg: can.Message) -> bool:
        """Send one frame without blocking; False when closed or refused."""
        bus = self.bus
        if bus is None:
            return False
        try:
            bus.send(msg)
        except _BUS_EXCEPTIONS as exc:
            if _error_code(exc) in _TX_FULL_ERRNOS or "buffer full" in str(exc).lower():
                self._record(BusFault.TX_QUEUE_FULL, exc)
            else:
                self._fail(BusFault.SEND_FAILED, exc)
            return False
        return True
