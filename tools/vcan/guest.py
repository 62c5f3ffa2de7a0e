"""Run a host command inside a qemu guest whose kernel has SocketCAN, with ``vcan0`` up.

The guest sees the host's whole file system (read-only underneath, writable in guest RAM through
an overlay) and one writable results folder at its host path, so a command written for the host
(the host's Python, venv, can-utils, files) runs unchanged; what it writes into the results folder
is on the host afterwards. ``-accel tcg``: KVM hangs at boot on this project's VMs (nested
virtualisation), and software emulation makes the guest several times slower than the host, so
the guest is for SocketCAN behaviour, never for timing.

numba keys its cache by CPU, and the guest's ``-cpu max`` is not the host CPU: the guest runs
with ``NUMBA_CPU_NAME=generic`` and a cache folder of its own (``numba_env``); run the same code
once on the host with that environment and the guest loads the compiled kernels instead of
compiling them under emulation.
"""

from __future__ import annotations

import os
import re
import shlex
import shutil
import subprocess
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path

from .initramfs import MARK, build_initramfs
from .kernel import GuestKernel, cache_dir, fetch_kernel, find_kernel

QEMU = "qemu-system-x86_64"
BUSYBOX = Path("/bin/busybox")
INSTALL_HINT = "apt-get install qemu-system-x86 busybox-static can-utils; python tools/vcan_guest.py prepare"

#: Host variables that describe the calling shell, not the program, and are not passed in.
_NOT_PASSED = {"PWD", "OLDPWD", "SHLVL", "_", "TERM", "COLUMNS", "LINES", "PYTEST_CURRENT_TEST"}
_NAME = re.compile(r"^[A-Za-z_][A-Za-z0-9_]*$")


class GuestError(RuntimeError):
    """The guest could not be prepared or did not get as far as running the command."""


@dataclass
class GuestResult:
    """What one guest run produced.

    Attributes
    ----------
    returncode : int or None
        The command's exit status; None when it did not finish (timeout).
    stdout, stderr : str
        The command's output.
    console : str
        The guest's serial console (kernel messages and ``/init``'s ``vcan-guest:`` lines).
    results_dir : Path
        The writable share; the command's files are here, its wrapper's under ``.guest/``.
    boot_s : float or None
        Guest uptime [s] when the command started: kernel boot, modules, vcan0, mounts.
    wall_s : float
        Host wall-clock time [s] of the whole run, qemu start to exit.
    timed_out : bool
        True when the run was killed at ``timeout_s``.
    mode : str
        ``"qemu"`` here; ``"host"`` when ``vcan.VcanRunner`` ran the command on the host's own vcan.
    """

    returncode: int | None
    stdout: str
    stderr: str
    console: str
    results_dir: Path
    boot_s: float | None
    wall_s: float
    timed_out: bool
    mode: str = "qemu"

    @property
    def ok(self) -> bool:
        return self.returncode == 0

    def describe(self) -> str:
        """A few lines for an assertion message: status, output tails, console tail."""
        status = "timed out" if self.timed_out else f"exit {self.returncode}"
        return (f"{self.mode} run {status} after {self.wall_s:.1f} s\n--- stdout\n{self.stdout[-3000:]}\n"
                f"--- stderr\n{self.stderr[-3000:]}\n--- console\n{self.console[-1500:]}")


def missing_tools() -> list[str]:
    """What the guest needs that this machine lacks (empty when a guest can be booted)."""
    missing = []
    if shutil.which(QEMU) is None:
        missing.append(f"{QEMU} (apt-get install qemu-system-x86)")
    if not _is_static(BUSYBOX):
        missing.append("a static busybox (apt-get install busybox-static)")
    if find_kernel(cache_dir()) is None:
        missing.append(f"the guest kernel in {cache_dir()} (python tools/vcan_guest.py prepare)")
    return missing


def prepare(cache: Path | None = None, fetch: bool = True) -> tuple[GuestKernel, Path]:
    """Kernel and initramfs, fetched and built if the cache lacks them.

    Parameters
    ----------
    cache : Path, optional
        Cache folder; ``kernel.cache_dir()`` by default.
    fetch : bool
        Download the kernel package when none is cached (else raise).
    """
    cache = cache or cache_dir()
    if not _is_static(BUSYBOX):
        raise GuestError(f"{BUSYBOX} is missing or not statically linked: apt-get install busybox-static")
    kernel = find_kernel(cache)
    if kernel is None:
        if not fetch:
            raise GuestError(f"no guest kernel in {cache}: python tools/vcan_guest.py prepare")
        kernel = fetch_kernel(cache)
    return kernel, build_initramfs(kernel, BUSYBOX, cache)


def numba_env(cache: Path | None = None) -> dict[str, str]:
    """numba settings under which host and guest share one compiled cache (see module docstring)."""
    cache = cache or cache_dir()
    return {"NUMBA_CPU_NAME": "generic", "NUMBA_CACHE_DIR": str(cache / "numba")}


#: [s] How long a boot may take to print its first console line (3-5 s under TCG here, up to
#: ~20 s with the host busy) before it counts as hung; and how many boots are tried. Once in a
#: CI dry run (2026-12-24) a guest printed nothing in 180 s, and the same test passed right after
#: with a 3.3 s boot.
BOOT_WAIT_S = 60.0
BOOT_TRIES = 2


def _booted(proc: subprocess.Popen, console: Path, wait_s: float) -> bool:
    """Whether the guest printed its first ``MARK`` line within ``wait_s`` (or qemu exited, which
    the caller reports)."""
    end = time.monotonic() + wait_s
    while time.monotonic() < end:
        if proc.poll() is not None or MARK in _read(console):
            return True
        time.sleep(0.2)
    return False


def run_in_guest(command: str | Sequence[str], results_dir: str | Path, timeout_s: float = 300.0, *,
                 env: Mapping[str, str] | None = None, cwd: str | Path | None = None,
                 memory_mb: int = 1536, cpus: int = 2, cache: Path | None = None) -> GuestResult:
    """Boot the guest, run ``command`` with ``vcan0`` up, collect its output and exit status.

    Parameters
    ----------
    command : str or sequence of str
        A ``/bin/sh -c`` command line, or an argument vector.
    results_dir : path
        Writable host folder shared into the guest at the same path (created if missing). Its path
        must be absolute-able without whitespace (it travels on the kernel command line).
    timeout_s : float
        Host wall-clock limit for boot plus command; the guest is killed after it. A boot that
        prints nothing in ``BOOT_WAIT_S`` is killed and tried once more within the same limit.
    env : mapping, optional
        Variables set for the command on top of the host's environment and ``numba_env``.
    cwd : path, optional
        Working directory inside the guest (same path as on the host); the current one by default.
    memory_mb, cpus : int
        Guest RAM (its overlay's writes live there too) and virtual CPUs.
    cache : Path, optional
        Cache folder; ``kernel.cache_dir()`` by default.

    Returns
    -------
    GuestResult

    Raises
    ------
    GuestError
        When qemu or the guest kernel is missing, or the guest failed before running the command.
    """
    if shutil.which(QEMU) is None:
        raise GuestError(f"{QEMU} not found: apt-get install qemu-system-x86")
    cache = cache or cache_dir()
    kernel, initrd = prepare(cache, fetch=False)
    results = Path(results_dir).resolve()
    if re.search(r"\s", str(results)):
        raise GuestError(f"results folder {results}: no whitespace allowed (kernel command line)")
    control = results / ".guest"
    shutil.rmtree(control, ignore_errors=True)
    control.mkdir(parents=True)
    full_env = {k: v for k, v in os.environ.items() if k not in _NOT_PASSED and _NAME.match(k)}
    full_env.update(numba_env(cache))
    full_env.update(env or {})
    Path(full_env["NUMBA_CACHE_DIR"]).mkdir(parents=True, exist_ok=True)
    _write_job(control, command, full_env, Path(cwd) if cwd else Path.cwd())

    model = "passthrough" if os.geteuid() == 0 else "none"
    share = f"security_model={model},multidevs=remap"
    argv = [
        QEMU, "-accel", "tcg", "-cpu", "max", "-m", str(memory_mb), "-smp", str(cpus),
        "-nodefaults", "-display", "none", "-no-reboot",
        "-serial", f"file:{control / 'console.log'}",
        "-kernel", str(kernel.vmlinuz), "-initrd", str(initrd),
        # TSC instead of the emulated HPET: a clock read costs 2 us instead of 9 us under TCG.
        "-append", f"console=ttyS0 quiet loglevel=3 panic=-1 clocksource=tsc tsc=reliable "
                   f"estrt_results={results}",
        "-device", "virtio-rng-pci",
        "-virtfs", f"local,path=/,mount_tag=hostroot,{share},readonly=on",
        "-virtfs", f"local,path={results},mount_tag=results,{share}",
    ]
    t0 = time.monotonic()
    for boots_left in range(BOOT_TRIES - 1, -1, -1):
        proc = subprocess.Popen(argv, stdin=subprocess.DEVNULL, stdout=subprocess.PIPE,
                                stderr=subprocess.STDOUT)
        if boots_left == 0 or _booted(proc, control / "console.log", min(BOOT_WAIT_S, timeout_s)):
            break
        proc.kill()  # no console line at all: the emulated boot hung; the command never started
        proc.communicate()
    timed_out = False
    try:
        qemu_out, _ = proc.communicate(timeout=max(timeout_s - (time.monotonic() - t0), 1.0))
    except subprocess.TimeoutExpired:
        proc.kill()
        qemu_out, _ = proc.communicate()
        timed_out = True
    wall = time.monotonic() - t0

    console = _read(control / "console.log")
    qemu_text = qemu_out.decode(errors="replace").strip()
    boot = re.search(rf"{MARK} up ([0-9.]+)", console)
    if boot is None and not timed_out:
        raise GuestError(f"guest did not start the command (qemu exit {proc.returncode}); "
                         f"qemu: {qemu_text[-500:]!r}; console: {console[-1500:]!r}")
    rc_text = _read(control / "rc").strip()
    return GuestResult(
        returncode=int(rc_text) if rc_text else None,
        stdout=_read(control / "stdout"), stderr=_read(control / "stderr"),
        console=console + (f"\n[qemu] {qemu_text}" if qemu_text else ""),
        results_dir=results, boot_s=float(boot.group(1)) if boot else None, wall_s=wall,
        timed_out=timed_out,
    )


def _write_job(control: Path, command: str | Sequence[str], env: Mapping[str, str], cwd: Path) -> None:
    line = command if isinstance(command, str) else shlex.join(command)
    exports = "\n".join(f"export {k}={shlex.quote(v)}" for k, v in sorted(env.items()))
    c = shlex.quote(str(control))
    (control / "job.sh").write_text(
        f"{exports}\ncd {shlex.quote(str(cwd))} || exit 1\n"
        f"/bin/sh -c {shlex.quote(line)} > {c}/stdout 2> {c}/stderr < /dev/null\n"
        f"echo $? > {c}/rc\n", encoding="utf-8")


def _read(path: Path) -> str:
    try:
        return path.read_text(encoding="utf-8", errors="replace")
    except FileNotFoundError:
        return ""


def _is_static(path: Path) -> bool:
    """True for an ELF executable without a program interpreter (a dynamic one names ``ld-linux``)."""
    try:
        head = path.read_bytes()[:8192]
    except OSError:
        return False
    return head.startswith(b"\x7fELF") and b"ld-linux" not in head
