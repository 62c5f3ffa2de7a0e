"""Real-time setup of the service process, every step best effort.

What a 4 ms loop on a general-purpose Linux needs (after openpilot's
``common/realtime.py: config_realtime_process``): a SCHED_FIFO priority so ordinary tasks cannot
delay a tick, CPU affinity to keep it on a quiet core, ``mlockall`` so no page fault stalls a
cycle, a short timer slack so receive timeouts wake on time, and the garbage collector kept out
of the cycle. A step the process may not take (no CAP_SYS_NICE or LimitRTPRIO, no
LimitMEMLOCK, a CPU that does not exist) is one warning and the service runs on without it.

The numba cache directory must be chosen before the kernels are imported: numba fixes a cached
function's cache location when its ``@njit(cache=True)`` decorator runs. The service keeps its
kernels in a folder per state of the package's sources (``by-source/<hash>``): numba invalidates
a cached kernel when its own file changes, not when a constant or a kernel it takes from another
file does, so an update that changes one module's layout constants (``friction_pf.EF_*`` read
by ``axle_bound``) would otherwise run on kernels compiled against the old layout, reading the
wrong columns without an error.
"""

from __future__ import annotations

import ctypes
import errno
import gc
import hashlib
import logging
import os
import shutil
import sys
from pathlib import Path

from .config import RealtimeConfig

log = logging.getLogger(__name__)

MCL_CURRENT = 1          #: <sys/mman.h>
MCL_FUTURE = 2
PR_SET_TIMERSLACK = 29   #: <linux/prctl.h>
PR_GET_TIMERSLACK = 30

#: Modules whose import decorates numba kernels; once one is imported the cache dir is fixed.
_KERNEL_MODULES = ("estimator_rt.io.e2e", "estimator_rt.io._codec_kernels", "estimator_rt.estimator",
                   "estimator_rt.loop")


def _libc():
    return ctypes.CDLL(None, use_errno=True)


def source_digest(package: Path | None = None) -> str:
    """16 hex digits of a SHA-256 over every source file (path and content) of ``package``, a
    directory; None: this package."""
    root = package if package is not None else Path(__file__).resolve().parent
    digest = hashlib.sha256()
    for p in sorted(root.rglob("*.py")):
        digest.update(str(p.relative_to(root)).encode() + b"\0" + p.read_bytes())
    return digest.hexdigest()[:16]


def source_cache_dir(base: str | Path, package: Path | None = None) -> Path:
    """``base``/by-source/<source_digest(package)>, made if missing, the folders of other source
    states beside it removed (module docstring).

    Raises
    ------
    OSError
        When the folder cannot be made.
    """
    by_source = Path(base) / "by-source"
    keyed = by_source / source_digest(package)
    os.makedirs(keyed, exist_ok=True)
    for old in by_source.iterdir():
        if old != keyed:
            shutil.rmtree(old, ignore_errors=True)
    return keyed


def apply_numba_cache_dir(path: str | None) -> str | None:
    """Point numba's cache at ``path``/by-source/<source_digest()> (NUMBA_CACHE_DIR) before any
    kernel is imported; ``path`` None: the environment's NUMBA_CACHE_DIR, if set, takes its place.
    Folders of other source states in by-source/ are removed (module docstring).

    Returns
    -------
    str or None
        The cache directory in effect; None: numba's default (``__pycache__`` beside the sources).
    """
    base = path if path is not None else os.environ.get("NUMBA_CACHE_DIR")
    if base is None:
        return None
    what = "realtime.numba_cache_dir" if path is not None else "NUMBA_CACHE_DIR"
    late = [m for m in _KERNEL_MODULES if m in sys.modules]
    if late:
        log.warning("%s=%s comes too late: %s already imported", what, base, late[0])
    try:
        path = str(source_cache_dir(base))
    except OSError as exc:
        log.warning("%s=%s: %s; numba picks its own cache", what, base, exc.strerror or exc)
        return os.environ.get("NUMBA_CACHE_DIR")
    os.environ["NUMBA_CACHE_DIR"] = path
    if "numba" in sys.modules:
        from numba.core import config as numba_config

        numba_config.reload_config()
    return path


def _step(done: list[str], what: str, fn) -> None:
    try:
        fn()
    except (OSError, ValueError, OverflowError) as exc:
        why = exc.strerror if isinstance(exc, OSError) and exc.strerror else str(exc)
        log.warning("real-time setup: %s not applied: %s", what, why)
        return
    done.append(what)


def _check(rc: int, what: str) -> None:
    if rc != 0:
        err = ctypes.get_errno()
        raise OSError(err, f"{what}: {os.strerror(err)}" + (
            " (raise LimitMEMLOCK / ulimit -l)" if err in (errno.EPERM, errno.ENOMEM, errno.EAGAIN)
            and what == "mlockall" else ""))


def lock_memory() -> None:
    """mlockall(MCL_CURRENT | MCL_FUTURE); raises OSError."""
    _check(_libc().mlockall(MCL_CURRENT | MCL_FUTURE), "mlockall")


def set_timer_slack(ns: int) -> None:
    """prctl(PR_SET_TIMERSLACK, ns) for the calling thread; raises OSError."""
    _check(_libc().prctl(PR_SET_TIMERSLACK, ctypes.c_ulong(ns), 0, 0, 0), "prctl(PR_SET_TIMERSLACK)")


def timer_slack_ns() -> int:
    """The calling thread's timer slack [ns] (prctl PR_GET_TIMERSLACK)."""
    return int(_libc().prctl(PR_GET_TIMERSLACK, 0, 0, 0, 0))


def apply_realtime(cfg: RealtimeConfig) -> list[str]:
    """Affinity, timer slack, memory lock and SCHED_FIFO for the calling (loop) thread.

    Call it from the loop thread after warm-up: the scheduling settings are per thread on Linux,
    and the memory lock should cover what compiling the kernels mapped.

    Returns
    -------
    list of str
        The steps applied; each refused step was logged as a warning instead.
    """
    done: list[str] = []
    if cfg.cpus:
        _step(done, f"CPU affinity {sorted(cfg.cpus)}", lambda: os.sched_setaffinity(0, cfg.cpus))
    if cfg.timer_slack_ns:
        _step(done, f"timer slack {cfg.timer_slack_ns} ns", lambda: set_timer_slack(cfg.timer_slack_ns))
    if cfg.lock_memory:
        _step(done, "mlockall", lock_memory)
    if cfg.priority:
        _step(done, f"SCHED_FIFO priority {cfg.priority}",
              lambda: os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(cfg.priority)))
    return done


def freeze_gc() -> int:
    """Collect once, move every object into the permanent generation, disable automatic gc.

    Returns the number of objects frozen. Later ``gc.collect()`` calls (the service runs them in
    slack time) only walk what was allocated since, which is little.
    """
    gc.collect()
    gc.freeze()
    gc.disable()
    return gc.get_freeze_count()
