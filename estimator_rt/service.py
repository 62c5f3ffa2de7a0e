"""``estimator-rt run``: the wiring of the live service around ``loop.Loop``.

Start-up order, each step logged once:

1. the numba cache directory (before any kernel module is imported);
2. codec, estimator and loop built from the config; a DBC that needs CAN FD on a bus without it
   is a ConfigError;
3. warm-up: every kernel compiled or loaded from the cache, filters reset;
4. the bus opened (after warm-up, so no backlog of stale frames waits for the first tick; a bus
   that does not open is one BusError);
5. real-time setup (affinity, timer slack, mlockall, SCHED_FIFO) and gc frozen;
6. SIGTERM / SIGINT handlers, then ``READY=1`` to systemd, then the loop.

SIGHUP is logged and otherwise ignored: the config (and the DBCs it names) is read once at
start-up, and a change on disk applies at the next restart. Reloading in the loop would mean
recompiling codec tables and re-seeding filters mid-drive; a restart does the same, explicitly.
Without the handler, SIGHUP's default action would kill the service without its last frames.

Every status period the loop calls back into ``Housekeeping`` in its slack time: ``WATCHDOG=1``
(from the loop thread itself, so a stuck loop is restarted), a gc collection, and every
``loop.summary_period_s`` a one-line log summary and ``STATUS=``. On a signal the loop finishes
its cycle (the last estimates are sent), the bus is closed, the counters are logged, exit 0.
"""

from __future__ import annotations

import dataclasses
import gc
import logging
import signal
import time

import can

from .config import Config, RealtimeConfig
from .errors import ConfigError
from .realtime import apply_numba_cache_dir, apply_realtime, freeze_gc
from .sdnotify import Notifier

log = logging.getLogger(__name__)


class Housekeeping:
    """What the loop does in slack time after each status frame (``Loop(housekeeping=...)``).

    Parameters
    ----------
    notifier : Notifier
    rt : RealtimeConfig
        ``gc_interval_s`` (0: no collections).
    summary_period_s : float
    clock_start_ns : int
        Monotonic time the first summary is counted from.
    """

    def __init__(self, notifier: Notifier, rt: RealtimeConfig, summary_period_s: float, clock_start_ns: int):
        self.notifier = notifier
        wd = notifier.watchdog_s
        # Half the timeout, as sd_watchdog_enabled(3) recommends.
        self._wd_ns = int(wd * 0.5e9) if wd else 0
        self._gc_ns = int(rt.gc_interval_s * 1e9)
        self._summary_ns = int(summary_period_s * 1e9)
        self._next_wd = clock_start_ns
        self._next_gc = clock_start_ns + self._gc_ns
        self._next_summary = clock_start_ns + self._summary_ns

    def __call__(self, loop, now_ns: int) -> None:
        if self._wd_ns and now_ns >= self._next_wd:
            self.notifier.watchdog()
            self._next_wd = now_ns + self._wd_ns
        if self._gc_ns and now_ns >= self._next_gc:
            gc.collect()
            self._next_gc = now_ns + self._gc_ns
        if now_ns >= self._next_summary:
            log.info("%s", loop.summary())
            self.notifier.status(status_line(loop, now_ns))
            self._next_summary = now_ns + self._summary_ns


def _ignore_hangup(_signum, _frame) -> None:
    log.warning("SIGHUP ignored: the config is read at start-up only; restart to apply changes")


def status_line(loop, now_ns: int) -> str:
    """Short health line for ``systemctl status``: cycles, misses, CPU p99, bus."""
    _, p99 = loop.stats_ns(loop.cpu_ns, loop.window)
    fault = loop.link.fault(now_ns)
    bus = "ok" if loop.link.healthy(now_ns) else (fault.name.lower() if fault else "closed")
    return f"cycles {loop.cycles}, missed {loop.missed}, cpu p99 {p99 / 1e3:.0f} us, bus {bus}"


def run(cfg: Config, *, interface: str | None = None, channel: str | None = None,
        notifier: Notifier | None = None) -> int:
    """Run the service until SIGTERM or SIGINT; returns the exit code (0).

    Parameters
    ----------
    cfg : Config
    interface, channel : str, optional
        Override ``bus.interface`` and ``bus.channel``.
    notifier : Notifier, optional
        Default: from the environment (NOTIFY_SOCKET, WATCHDOG_USEC).

    Raises
    ------
    ConfigError, CodecError
        Bad config, DBC or signal map (exit code 2 in the CLI).
    BusError
        The bus cannot be opened as configured (exit code 1), e.g. the interface's driver package
        is missing (an interface python-can does not know is a ConfigError). An interface that is
        not there yet (a missing can0, an adapter not plugged in) is not an error: the service
        starts without it and retries.
    """
    bus_cfg = dataclasses.replace(cfg.bus, interface=interface or cfg.bus.interface,
                                  channel=channel or cfg.bus.channel)
    if bus_cfg.interface not in can.interfaces.BACKENDS:  # before the warm-up, not after it
        raise ConfigError(str(cfg.source), "--interface" if interface else "bus.interface",
                          f"unknown CAN interface {bus_cfg.interface!r}; python-can has: "
                          f"{', '.join(sorted(can.interfaces.BACKENDS))}")
    cache_dir = apply_numba_cache_dir(cfg.realtime.numba_cache_dir)
    # The kernel modules are imported only now, so that the cache directory above applies.
    from .clock import SYSTEM_CLOCK
    from .estimator import Estimator
    from .io.bus import BusLink, frames_needing_fd
    from .io.codec import load_codec
    from .loop import Loop

    decoder, encoder = load_codec(cfg)
    long = frames_needing_fd(cfg, decoder.dbcs, encoder.frames)
    if long and not bus_cfg.fd:
        raise ConfigError(str(cfg.source), "bus.fd", f"{', '.join(long)} longer than 8 bytes: needs fd: true")
    estimator = Estimator(cfg, decoder.timeouts_s, decoder.mapped, decoder.quanta_si)
    link = BusLink(bus_cfg, decoder.can_filters, background_open=True)
    notifier = notifier or Notifier()
    loop = Loop(cfg, estimator, decoder, encoder, link)

    t = time.perf_counter()
    loop.warm_up()
    log.info("warm-up %.2f s (numba cache: %s)", time.perf_counter() - t, cache_dir or "numba default")
    link.open(retry_if_absent=True)
    try:
        done = apply_realtime(cfg.realtime)
        if cfg.realtime.gc_freeze:
            done.append(f"gc frozen ({freeze_gc()} objects)")
        log.info("real-time setup: %s", ", ".join(done) or "nothing requested")

        handlers = {sig: signal.signal(sig, lambda *_: loop.request_stop())
                    for sig in (signal.SIGTERM, signal.SIGINT)}
        handlers[signal.SIGHUP] = signal.signal(signal.SIGHUP, _ignore_hangup)
        loop.housekeeping = Housekeeping(notifier, cfg.realtime, cfg.loop.summary_period_s,
                                         SYSTEM_CLOCK.now_ns())
        try:
            notifier.ready(f"running on {bus_cfg.interface}:{bus_cfg.channel}, "
                           f"{cfg.loop.period_s * 1e3:g} ms period")
            log.info("running on %s:%s, period %g ms, %d input frame IDs", bus_cfg.interface,
                     bus_cfg.channel, cfg.loop.period_s * 1e3, len(decoder.frame_ids))
            loop.run()
        finally:
            for sig, handler in handlers.items():
                signal.signal(sig, handler)
    finally:
        notifier.stopping("stopping")
        link.close()
        gc.unfreeze()
        gc.enable()
    log.info("stopped: %s", loop.summary())
    return 0
