"""Tests of ``estimator-rt run`` (estimator_rt.service, sdnotify, realtime, the systemd unit).

The end-to-end test runs the service in this process on python-can's ``virtual`` interface while
a replay thread plays a simulated drive onto the same channel at the logged pace, and a third bus
records what the service sends. Process-level behaviour (SIGTERM, sd_notify, exit codes) runs
``python -m estimator_rt.cli run`` as a subprocess against a real AF_UNIX datagram socket.
"""

from __future__ import annotations

import dataclasses
import logging
import os
import re
import shutil
import signal
import socket
import subprocess
import sys
import threading
import time
from pathlib import Path

import can
import cantools
import numpy as np
import pytest

from estimator_rt import realtime, service
from estimator_rt.config import RealtimeConfig, load_config
from estimator_rt.io.e2e import is_sealed
from estimator_rt.offline import read_log, replay
from estimator_rt.outputs import Out
from estimator_rt.sdnotify import Notifier
from estimator_rt.sim import simulate

ROOT = Path(__file__).resolve().parents[1]
CFG = load_config(ROOT / "config" / "default.yaml")
DB = cantools.database.load_file(str(ROOT / "dbc" / "estimator_rt.dbc"))
UNIT = ROOT / "config" / "systemd" / "estimator-rt.service"
#: Real-time steps a shared test machine must not take (SCHED_FIFO, locking GBs of RAM).
TEST_RT = RealtimeConfig(priority=0, lock_memory=False)


class RecordingNotifier(Notifier):
    """A Notifier that keeps what it would send and flags READY=1."""

    def __init__(self):
        super().__init__({})
        self.sent: list[str] = []
        self.is_ready = threading.Event()

    def notify(self, *lines: str) -> bool:
        self.sent.append("\n".join(lines))
        if "READY=1" in lines:
            self.is_ready.set()
        return True


def _listen(path: str) -> socket.socket:
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind(path)
    sock.settimeout(0.2)
    return sock


def _drain(sock: socket.socket, until: float, want: str | None = None) -> list[str]:
    got = []
    while time.monotonic() < until:
        try:
            got.append(sock.recv(4096).decode())
        except TimeoutError:
            continue
        if want is not None and want in got[-1]:
            break
    return got


# ------------------------------------------------------------------ sd_notify


def test_sd_notify_messages_arrive_on_a_real_socket(tmp_path):
    path = str(tmp_path / "notify")
    sock = _listen(path)
    n = Notifier({"NOTIFY_SOCKET": path, "WATCHDOG_USEC": "2000000"})
    assert n.enabled and n.watchdog_s == 2.0
    assert n.ready("running") and n.watchdog() and n.status("cycles 5") and n.stopping("bye")
    assert [sock.recv(4096).decode() for _ in range(4)] == [
        "READY=1\nSTATUS=running", "WATCHDOG=1", "STATUS=cycles 5", "STOPPING=1\nSTATUS=bye"]
    n.close()
    sock.close()


def test_sd_notify_abstract_socket_watchdog_pid_and_absent_socket():
    name = f"estimator-rt-test-{os.getpid()}"
    sock = socket.socket(socket.AF_UNIX, socket.SOCK_DGRAM)
    sock.bind("\0" + name)
    sock.settimeout(2.0)
    n = Notifier({"NOTIFY_SOCKET": "@" + name, "WATCHDOG_USEC": "500000", "WATCHDOG_PID": "1"})
    assert n.watchdog_s is None  # the watchdog is another process's
    assert n.watchdog() and sock.recv(64) == b"WATCHDOG=1"
    sock.close()
    assert not n.notify("READY=1")  # nobody listens any more: False, never an exception
    off = Notifier({})
    assert not off.enabled and not off.ready("x") and off.watchdog_s is None


# ------------------------------------------------------------------ real-time setup


def test_realtime_steps_that_are_refused_are_warnings(monkeypatch, caplog):
    def refuse(*_args):
        raise PermissionError(1, "Operation not permitted")

    monkeypatch.setattr(os, "sched_setscheduler", refuse)
    monkeypatch.setattr(os, "sched_setaffinity", refuse)
    monkeypatch.setattr(realtime, "lock_memory", lambda: refuse())
    cfg = RealtimeConfig(priority=40, cpus=(0,), lock_memory=True, timer_slack_ns=2000)
    with caplog.at_level(logging.WARNING, logger="estimator_rt.realtime"):
        done = realtime.apply_realtime(cfg)
    assert done == ["timer slack 2000 ns"]
    assert realtime.timer_slack_ns() == 2000
    refused = [r.getMessage() for r in caplog.records]
    assert len(refused) == 3 and all("not applied: Operation not permitted" in m for m in refused)
    realtime.set_timer_slack(50_000)


def _python_without_numba_cache_dir(code: str) -> subprocess.CompletedProcess:
    """``python -c code`` in the checkout, NUMBA_CACHE_DIR unset; asserts it exits 0."""
    env = {k: v for k, v in os.environ.items() if k != "NUMBA_CACHE_DIR"}
    proc = subprocess.run([sys.executable, "-c", code], cwd=ROOT, env=env, capture_output=True, text=True,
                          timeout=120)
    assert proc.returncode == 0, proc.stderr
    return proc


def test_numba_cache_dir_is_set_before_kernels_are_imported(tmp_path):
    cache = tmp_path / "numba-cache"
    code = ("import sys; from estimator_rt import realtime; "
            f"print(realtime.apply_numba_cache_dir({str(cache)!r})); "
            "import estimator_rt.io.e2e as e; e.crc8_sae_j1850(b'123456789'); "
            "import numba.core.config as c; print(c.CACHE_DIR)")
    proc = _python_without_numba_cache_dir(code)
    keyed = cache / "by-source" / realtime.source_digest()
    assert proc.stdout.split() == [str(keyed), str(keyed)]
    assert list(keyed.rglob("*.nbi"))  # the CRC kernel was cached there


def test_the_service_cache_is_a_folder_per_state_of_the_sources(tmp_path):
    """numba re-checks only a kernel's own file: after an update that changed a layout constant
    in another module, a shared cache ran kernels compiled against the old layout (a reviewing
    helper's finding). Each source state gets its own folder, older ones are removed, and the
    environment's NUMBA_CACHE_DIR (the systemd unit's) is keyed the same way. (In a process of its
    own: the call points this process's numba at the folder.)"""
    stale = tmp_path / "by-source" / "0123456789abcdef"
    stale.mkdir(parents=True)
    code = ("import os; from estimator_rt import realtime; "
            f"print(realtime.apply_numba_cache_dir({str(tmp_path)!r})); "
            f"os.environ['NUMBA_CACHE_DIR'] = {str(tmp_path / 'env')!r}; "
            "print(realtime.apply_numba_cache_dir(None)); del os.environ['NUMBA_CACHE_DIR']; "
            "print(realtime.apply_numba_cache_dir(None))")
    proc = _python_without_numba_cache_dir(code)
    key = realtime.source_digest()
    want = [str(tmp_path / "by-source" / key), str(tmp_path / "env" / "by-source" / key), "None"]
    assert proc.stdout.split() == want
    assert not stale.exists() and (tmp_path / "by-source" / key).is_dir()


# ------------------------------------------------------------------ end to end on virtual


def _play(frames, channel: str, ready: threading.Event, done: threading.Event, sent_wall: list):
    """Replay thread: wait for READY, send each frame at its logged pace, then SIGTERM.

    READY=1 comes after the service installed its signal handlers; without it no signal is sent
    (it would end the test process instead).
    """
    if not ready.wait(120.0) or done.is_set():
        return
    bus = can.Bus(interface="virtual", channel=channel)
    try:
        t_first = frames[0].timestamp
        start = time.monotonic()
        sent_wall.append(time.time())  # virtual stamps received frames with time.time()
        for m in frames:
            delay = start + (m.timestamp - t_first) - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            bus.send(m)
        time.sleep(0.05)
    finally:
        bus.shutdown()
        if not done.is_set():
            os.kill(os.getpid(), signal.SIGTERM)


@pytest.mark.flaky(reruns=1)
@pytest.mark.parametrize("manoeuvre", ["cornering_braking", "braking_mu_step_strong"])
def test_virtual_bus_end_to_end_matches_offline(manoeuvre, tmp_path, caplog):
    cfg = dataclasses.replace(CFG, realtime=TEST_RT)
    sim = simulate(manoeuvre, cfg.vehicle, tmp_path, seed=1)
    frames = list(read_log(sim.log_path))
    ref = replay(frames, cfg)
    channel = f"e2e-{manoeuvre}"
    recorder = can.Bus(interface="virtual", channel=channel)
    notifier = RecordingNotifier()
    sent_wall: list[float] = []
    done = threading.Event()
    player = threading.Thread(target=_play, args=(frames, channel, notifier.is_ready, done, sent_wall))
    player.start()
    try:
        with caplog.at_level(logging.INFO, logger="estimator_rt"):
            rc = service.run(cfg, interface="virtual", channel=channel, notifier=notifier)
    finally:
        done.set()
        notifier.is_ready.set()  # releases a player still waiting when run failed early
        player.join()
    got = []
    while (m := recorder.recv(0)) is not None:
        got.append(m)
    recorder.shutdown()
    assert rc == 0

    # Every recorded frame decodes and is sealed; the alive counters never skip or repeat.
    by_id: dict[int, list] = {}
    for m in got:
        assert is_sealed(bytes(m.data))
        by_id.setdefault(m.arbitration_id, []).append((m.timestamp, DB.decode_message(
            m.arbitration_id, m.data, decode_choices=False)))
    side, fric, stat, health, state = (by_id[i] for i in (0x300, 0x301, 0x302, 0x303, 0x304))
    for frames_of_id, key in ((side, "ES_Counter"), (fric, "EF_Counter"), (state, "EFS_Counter"),
                              (stat, "ST_Counter")):
        counters = np.array([d[key] for _, d in frames_of_id])
        assert np.all(np.diff(counters) % 16 == 1)
    # Once per cycle: as many EST_Sideslip/EST_Friction/EST_FrictionState as cycles run, status
    # every 25th, and
    # cycles + missed deadlines cover the run's time at 4 ms.
    stopped = next(r.getMessage() for r in caplog.records if r.getMessage().startswith("stopped:"))
    cycles, missed = (int(x) for x in re.match(r"stopped: cycles (\d+), missed (\d+)", stopped).groups())
    assert len(side) == len(fric) == len(state) == cycles
    assert len(stat) == len(health) == -(-cycles // 25)
    span = side[-1][0] - side[0][0]
    assert abs((cycles - 1 + missed) - span / CFG.loop.period_s) <= 3, (cycles, missed, span)
    assert stat[-1][1]["MissedDeadlines"] <= missed and health[-1][1]["BusErrors"] == 0
    intervals = np.diff([t for t, _ in side])
    assert np.median(intervals) == pytest.approx(CFG.loop.period_s, abs=0.5e-3)
    assert notifier.sent[-1].startswith("STOPPING=1")

    # β̂ and μ̂ against offline, at the same log time (the tick phase differs by up to 4 ms).
    t_log = frames[0].timestamp + np.array([t for t, _ in side]) - sent_wall[0]
    inside = (t_log >= ref.t_s[0]) & (t_log <= ref.t_s[-1])
    live_valid = np.array([d["SideslipValid"] for _, d in side]) == 1
    ref_valid = np.interp(t_log, ref.t_s, ref.outputs[:, Out.SIDESLIP_VALID]) > 0.99
    both = inside & live_valid & ref_valid
    assert both.sum() >= 0.95 * (inside & ref_valid).sum(), (both.sum(), (inside & ref_valid).sum())
    beta = np.array([d["SideslipAngle"] for _, d in side])
    d_beta = np.abs(beta - np.degrees(np.interp(t_log, ref.t_s, ref.outputs[:, Out.BETA])))[both]
    # Offline alone: a 1-3 ms tick phase shift moves β̂ by ≤ 0.05° rms, another filter seed by
    # 0.1° rms (0.2° p95). Live adds the VM's stalls (missed ticks, late frames).
    beta_rms, beta_p95 = np.sqrt(np.mean(d_beta**2)), np.percentile(d_beta, 95)
    assert beta_rms <= 0.25 and beta_p95 <= 0.5, (beta_rms, beta_p95, stopped)
    t_fr = frames[0].timestamp + np.array([t for t, _ in fric]) - sent_wall[0]
    compared = 0
    for i, w in enumerate(("FL", "FR", "RL", "RR")):
        mu = np.array([d[f"Mu{w}"] for _, d in fric])
        conf = np.array([d[f"MuConf{w}"] for _, d in fric])
        ref_conf = np.interp(t_fr, ref.t_s, ref.outputs[:, Out.MU_CONF_FL + i])
        sel = (t_fr >= ref.t_s[0]) & (t_fr <= ref.t_s[-1]) & (conf > 0.5) & (ref_conf > 0.5)
        if sel.sum() < 50:
            continue
        compared += 1
        d_mu = np.abs(mu - np.interp(t_fr, ref.t_s, ref.outputs[:, Out.MU_FL + i]))[sel]
        # Offline: phase shift ≤ 0.016 rms, another seed ≤ 0.011 rms; μ̂ is sent in 0.01 steps.
        mu_rms, mu_p95 = np.sqrt(np.mean(d_mu**2)), np.percentile(d_mu, 95)
        assert mu_rms <= 0.1 and mu_p95 <= 0.15, (w, mu_rms, mu_p95, stopped)
    # The braking drive excites all four wheels; cornering only briefly at its end (not required).
    assert compared == 4 or manoeuvre != "braking_mu_step_strong"


# ------------------------------------------------------------------ the process


def _write_config(tmp_path: Path, extra: str = "") -> Path:
    path = tmp_path / "service.yaml"
    path.write_text(
        f"vehicle: {ROOT / 'config' / 'vehicles' / 'evoque.yaml'}\n"
        f"dbc: [{ROOT / 'dbc' / 'estimator_rt.dbc'}]\n"
        "signals:\n"
        "  yaw_rate: {message: IMU_Data, signal: YawRate, factor: 0.017453292519943295, timeout_s: 0.05}\n"
        "realtime: {priority: 0, lock_memory: false}\n" + extra,
        encoding="utf-8")
    return path


def _cli(*args, env=None, **kw):
    return subprocess.Popen([sys.executable, "-m", "estimator_rt.cli", *args], cwd=ROOT,
                            env=env or dict(os.environ), stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, **kw)


@pytest.mark.parametrize("sig", [signal.SIGTERM, signal.SIGINT])
def test_signal_ends_run_cleanly_with_sd_notify(tmp_path, sig):
    cfg = _write_config(tmp_path, "loop: {summary_period_s: 0.5}\n")
    path = str(tmp_path / "notify")
    sock = _listen(path)
    env = dict(os.environ, NOTIFY_SOCKET=path, WATCHDOG_USEC="400000")
    proc = _cli("run", "--config", str(cfg), "--interface", "virtual", "--channel", f"sig-{sig}", env=env)
    try:
        ready = _drain(sock, time.monotonic() + 120, want="READY=1")
        assert ready and ready[-1].startswith("READY=1\nSTATUS=running on virtual:sig-"), ready
        running = _drain(sock, time.monotonic() + 1.5)
        t_sig = time.monotonic()
        proc.send_signal(sig)
        out, err = proc.communicate(timeout=30)
        t_exit = time.monotonic() - t_sig
    finally:
        if proc.poll() is None:
            proc.kill()
    stopping = _drain(sock, time.monotonic() + 0.5)
    sock.close()
    assert proc.returncode == 0, err
    assert t_exit < 3.0  # the loop itself stops within a cycle; the rest is interpreter exit
    # WATCHDOG=1 every half WATCHDOG_USEC (0.2 s) from the loop; STATUS= with each summary.
    assert 5 <= running.count("WATCHDOG=1") <= 10
    assert any(re.match(r"STATUS=cycles \d+, missed \d+, cpu p99 \d+ us, bus ok", m) for m in running)
    assert stopping and stopping[-1].startswith("STOPPING=1")
    lines = err.strip().splitlines()
    assert re.search(r"stopped: cycles \d+, missed \d+, cpu p99", lines[-1]), err
    assert any("warm-up" in line for line in lines) and any("real-time setup" in line for line in lines)


def test_bad_config_and_unopenable_bus_exit_codes(tmp_path):
    bad = _write_config(tmp_path, "bus: {bitrat: 500000}\n")
    proc = _cli("run", "--config", str(bad))
    _, err = proc.communicate(timeout=60)
    assert proc.returncode == 2
    assert err.strip().count("\n") == 0 and "bus.bitrat: unknown key" in err and str(bad) in err
    good = _write_config(tmp_path)
    # An interface python-can does not know is an argument error, said before the warm-up.
    proc = _cli("run", "--config", str(good), "--interface", "no_such_interface", "--channel", "x")
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 2
    last = err.strip().splitlines()[-1]
    assert "--interface: unknown CAN interface 'no_such_interface'; python-can has:" in last, err
    # One it knows but cannot use here (Windows only) is a runtime failure; a missing one is
    # retried (tests/test_bus.py).
    proc = _cli("run", "--config", str(good), "--interface", "vector", "--channel", "x")
    _, err = proc.communicate(timeout=120)
    assert proc.returncode == 1
    last = err.strip().splitlines()[-1]
    assert last.startswith("estimator-rt: cannot open CAN bus vector:x:"), err


def test_check_config_prints_the_mapping_table():
    proc = _cli("check-config", str(ROOT / "config" / "default.yaml"))
    out, err = proc.communicate(timeout=60)
    assert proc.returncode == 0, err
    row = r"yaw_rate\s+IMU_Data \(estimator_rt.dbc\)\s+0x130\s+YawRate \[deg/s\]\s+x 0.0174533\s+50 ms"
    assert re.search(row, out)
    assert re.search(r"EST_Health\s+0x303\s+8 B\s+100 ms\s+CRC, counter, BusFault", out)
    assert re.search(r"EST_FrictionState\s+0x304\s+8 B\s+4 ms", out)  # once left out of the table
    assert out.strip().splitlines()[-1].endswith("bus virtual:vcan0")


# ------------------------------------------------------------------ systemd unit


def test_systemd_unit_passes_systemd_analyze_verify(tmp_path):
    if shutil.which("systemd-analyze") is None:
        pytest.skip("needs systemd-analyze (apt-get install systemd); .ci/run installs it")
    text = UNIT.read_text(encoding="utf-8")
    for key in ("Type=notify", "WatchdogSec=", "Restart=on-failure", "NoNewPrivileges=yes",
                "ProtectSystem=strict", "LimitRTPRIO=", "LimitMEMLOCK=", "User=estimator-rt",
                "NotifyAccess=main", "AF_CAN"):
        assert key in text, key
    # verify checks that ExecStart's program exists: point it at this checkout's entry point.
    exe = shutil.which("estimator-rt") or sys.executable
    exec_start = re.search(r"^ExecStart=(\S+)", text, re.M).group(1)
    unit = tmp_path / UNIT.name
    unit.write_text(text.replace(exec_start, exe, 1), encoding="utf-8")
    proc = subprocess.run(["systemd-analyze", "verify", str(unit)], capture_output=True, text=True,
                          timeout=60)
    assert proc.returncode == 0, proc.stdout + proc.stderr
    assert UNIT.name not in proc.stderr, proc.stderr  # no warning about our unit at all
