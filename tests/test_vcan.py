"""Real SocketCAN: the guest runner, python-can and can-utils on ``vcan0``.

The runner's pieces (module order, initramfs format, the skip reason) are checked here without a
guest; the rest runs where ``vcan0`` exists (``vcan`` fixture in conftest.py: the host's own vcan,
else the qemu guest of tools/vcan, else skipped with what to install).
"""

from __future__ import annotations

import gzip
import json
import re
import sys
from pathlib import Path

import can
import pytest

from tools.vcan import find_vcan
from tools.vcan.initramfs import INIT_SCRIPT, build_initramfs
from tools.vcan.kernel import GuestKernel, KernelError, load_order, module_depends, module_index

TESTS = Path(__file__).resolve().parent
REPO = TESTS.parent
SCENARIOS = TESTS / "vcan_scenarios.py"
#: Seconds of the simulated drive the end-to-end tests replay: the sine steer's first cycles,
#: |β| up to 1.9°; one guest run of the service with it takes 1-2 minutes (40 s of it Python start).
DRIVE_S = 10.0


def _fake_module(path: Path, name: str, depends: str) -> None:
    path.parent.mkdir(parents=True, exist_ok=True)
    modinfo = f"license=GPL\0depends={depends}\0name={name}\0vermagic=6.1\0"
    path.write_bytes(b"\x7fELF junk\0" + modinfo.encode())


def test_a_guest_boot_that_prints_nothing_counts_as_hung(tmp_path):
    """``run_in_guest`` kills a boot without a console line in ``BOOT_WAIT_S`` and boots once more
    (a CI dry run's guest once printed nothing in 180 s; the same test passed right after)."""
    from tools.vcan import guest

    class Qemu:
        def __init__(self, rc=None):
            self.rc = rc

        def poll(self):
            return self.rc

    console = tmp_path / "console.log"
    assert not guest._booted(Qemu(), console, 0.3)
    console.write_text(f"{guest.MARK} up 3.31\n")
    assert guest._booted(Qemu(), console, 0.3)
    console.unlink()
    assert guest._booted(Qemu(rc=1), console, 0.3)  # qemu exited: run_in_guest reports why
    assert guest.BOOT_TRIES == 2 and guest.BOOT_WAIT_S < 180


def test_module_order_puts_dependencies_first(tmp_path):
    root = tmp_path / "kernel"
    _fake_module(root / "drivers/net/can/vcan.ko", "vcan", "can-dev")
    _fake_module(root / "drivers/net/can/dev/can-dev.ko", "can_dev", "")
    _fake_module(root / "net/can/can-raw.ko", "can_raw", "can")
    _fake_module(root / "net/can/can.ko", "can", "")
    _fake_module(root / "fs/9p/9p.ko", "9p", "9pnet,netfs")
    _fake_module(root / "net/9p/9pnet.ko", "9pnet", "")
    _fake_module(root / "fs/netfs/netfs.ko", "netfs", "")
    index = module_index(root)
    assert module_depends(index["vcan"]) == ["can_dev"]
    assert module_depends(index["can"]) == []
    order = [name for name, _ in load_order(index, ["vcan", "can-raw", "9p"])]
    assert order == ["can_dev", "vcan", "can", "can_raw", "9pnet", "netfs", "9p"]


def test_module_order_reports_missing_and_cycles(tmp_path):
    _fake_module(tmp_path / "a.ko", "a", "b")
    _fake_module(tmp_path / "b.ko", "b", "a")
    _fake_module(tmp_path / "c.ko", "c", "nowhere")
    index = module_index(tmp_path)
    with pytest.raises(KernelError, match="cycle"):
        load_order(index, ["a"])
    with pytest.raises(KernelError, match="nowhere not in the kernel package"):
        load_order(index, ["c"])


def _read_newc(data: bytes) -> dict[str, tuple[int, tuple[int, int], bytes]]:
    """Plain reader of the newc cpio format: name → (mode, (rdevmajor, rdevminor), data)."""
    entries, pos = {}, 0
    while True:
        assert data[pos:pos + 6] == b"070701", f"bad magic at {pos}"
        f = [int(data[pos + 6 + 8 * i: pos + 14 + 8 * i], 16) for i in range(13)]
        name_start = pos + 110
        name = data[name_start:name_start + f[11] - 1].decode()
        body = name_start + f[11] + (-(110 + f[11]) % 4)
        if name == "TRAILER!!!":
            return entries
        entries[name] = (f[1], (f[9], f[10]), data[body:body + f[6]])
        pos = body + f[6] + (-f[6] % 4)


def test_initramfs_holds_init_busybox_modules_and_console(tmp_path):
    mods = tmp_path / "modules"
    mods.mkdir()
    for name in ("can", "vcan"):
        (mods / f"{name}.ko").write_bytes(name.encode() * 3)
    kernel = GuestKernel("6.1.0-test", tmp_path / "vmlinuz", (mods / "can.ko", mods / "vcan.ko"))
    busybox = tmp_path / "busybox"
    busybox.write_bytes(b"\x7fELF static busybox")
    cache = tmp_path / "cache"
    path = build_initramfs(kernel, busybox, cache)
    entries = _read_newc(gzip.decompress(path.read_bytes()))
    assert entries["init"][0] == 0o100755 and entries["init"][2].decode() == INIT_SCRIPT
    assert entries["bin/busybox"][2] == busybox.read_bytes()
    assert entries["dev/console"][:2] == (0o020600, (5, 1))
    assert entries["modules/load-order"][2] == b"can\nvcan\n"
    assert entries["modules/vcan.ko"][2] == b"vcanvcanvcan"
    assert build_initramfs(kernel, busybox, cache) == path  # cached by content
    (mods / "vcan.ko").write_bytes(b"changed")
    assert build_initramfs(kernel, busybox, cache) != path
    assert len(list((cache / "initrd").glob("*.gz"))) == 1


def test_no_vcan_skip_reason_names_what_to_install(monkeypatch, tmp_path):
    monkeypatch.setenv("ESTIMATOR_RT_VCAN", "off")
    assert find_vcan() == (None, "vcan tests turned off (ESTIMATOR_RT_VCAN=off)")
    monkeypatch.setenv("ESTIMATOR_RT_VCAN", "qemu")
    monkeypatch.setenv("ESTIMATOR_RT_VCAN_CACHE", str(tmp_path / "empty"))
    runner, why = find_vcan()
    assert runner is None
    assert "python tools/vcan_guest.py prepare" in why and "apt-get install" in why
    assert "\n" not in why


def test_runner_returns_exit_status_output_and_files(vcan, tmp_path):
    out = tmp_path / "results"
    marker = TESTS.parent / "written_by_vcan_guest_test"
    res = vcan.run(f"echo to-stdout; echo to-stderr >&2; echo data > {out}/file.txt; "
                   f"{'touch ' + str(marker) + '; ' if vcan.mode == 'qemu' else ''}exit 3", out, 120)
    print(f"\n{vcan.mode}: boot {res.boot_s} s, whole run {res.wall_s:.1f} s wall")
    assert res.returncode == 3, res.describe()
    assert res.stdout == "to-stdout\n" and res.stderr == "to-stderr\n"
    assert (out / "file.txt").read_text() == "data\n"
    assert not marker.exists(), "the guest wrote into the host's file system outside the results folder"


def test_python_can_and_can_utils_on_vcan0(vcan, tmp_path):
    out = tmp_path / "basic"
    res = vcan.run([sys.executable, str(SCENARIOS), "basic", str(out)], out, 180)
    print(f"\n{vcan.mode}: boot {res.boot_s} s, run {res.wall_s:.1f} s wall")
    assert res.ok, res.describe()
    summary = json.loads((out / "summary.json").read_text())
    assert summary["channel_info"] == "socketcan channel 'vcan0'"
    assert summary["from_cansend"] == [0x123, "deadbeef", False]
    assert summary["from_python_can"] == [[0x456, "010203", False], [0x1ABCDE0, "0001020304050607", True]]
    recorded = [(m.arbitration_id, m.data.hex(), m.is_extended_id)
                for m in can.CanutilsLogReader(str(out / "candump.log")) if m.arbitration_id != 0x7FF]
    assert recorded == [(0x123, "deadbeef", False), (0x456, "010203", False),
                        (0x1ABCDE0, "0001020304050607", True)]


@pytest.fixture(scope="module")
def drive(tmp_path_factory) -> Path:
    """The first ``DRIVE_S`` seconds of a simulated sine-steer drive (candump -L, as the simulator writes)."""
    from estimator_rt.config import load_config
    from estimator_rt.sim import simulate

    d = tmp_path_factory.mktemp("drive")
    full = simulate("sine_steer", load_config(REPO / "config" / "default.yaml").vehicle, d, seed=0).log_path
    short = d / "sine_steer_head.log"
    short.write_text("".join(line for line in full.read_text().splitlines(keepends=True)
                             if float(line[1:line.index(")")]) < DRIVE_S))
    return short


def _frames(path: Path) -> list[can.Message]:
    return list(can.CanutilsLogReader(str(path)))


def _key(m: can.Message):
    return m.arbitration_id, m.is_extended_id, m.is_remote_frame, bytes(m.data)


def test_replay_onto_socketcan_vcan0(vcan, drive, tmp_path):
    """``estimator-rt replay --interface socketcan`` as seen by candump: every frame, in order, at pace."""
    out = tmp_path / "replay"
    head = out / "head.log"
    out.mkdir()
    head.write_text("".join(line for line in drive.read_text().splitlines(keepends=True)
                            if float(line[1:line.index(")")]) < 2.0))
    script = (f"candump -L vcan0 > {out}/bus.log & sleep 1; "
              f"{sys.executable} -m estimator_rt.cli replay {head} --channel vcan0 --speed 2; rc=$?; "
              f"sleep 0.5; kill $!; exit $rc")
    res = vcan.run(script, out, 180)
    print(f"\n{vcan.mode}: boot {res.boot_s} s, run {res.wall_s:.1f} s wall")
    assert res.ok, res.describe()
    sent, seen = _frames(head), _frames(out / "bus.log")
    assert [_key(m) for m in seen] == [_key(m) for m in sent]
    span_seen = seen[-1].timestamp - seen[0].timestamp
    span_log = sent[-1].timestamp - sent[0].timestamp
    # At 2x the 2 s of log take 1 s; the guest is slow and stalls, so only the gross pace is checked
    # here (tests/test_replay.py checks it to the millisecond on the host).
    assert span_log / 2 - 0.05 < span_seen < span_log / 2 + 0.5, (span_seen, span_log)
    assert res.stdout.startswith(f"{head}: {len(sent)} frames sent to socketcan:vcan0 in 1 pass(es)")


#: Loop period [s] of the service and of the offline reference in the qemu guest. Under TCG one cycle
#: costs p99 7-30 ms of thread CPU with the player and candump beside it (2026-12-12, 4 ms: 380 of
#: 2693 deadlines missed; 2026-12-24, 10 ms: 50-86 of ~1100 missed, and where the cycle stayed over
#: its period the socket backlog grew until the inputs read were seconds old and timed out), so
#: the guest ticks at 20 ms (three runs of both tests: 0-1 missed, β̂ rms 0.019-0.050°, max
#: 0.06-0.21°); on a host with its own vcan it is ``loop.period_s`` of config/default.yaml (4 ms).
GUEST_PERIOD_S = 0.020
#: Seconds the service may take from start to its first EST_Sideslip. In the guest it is 35-100 s
#: of Python imports and numba cache loads (more while the host is busy: once over 120 s with three
#: other test runs on the host); a compile under emulation (cache missed) takes minutes, and
#: failing here says so instead of using up the guest's time.
READY_TIMEOUT_S = 240.0

#: |β̂ live − β̂ offline| bounds [deg]: the live ticks see the frames at a different phase and, in
#: the guest, late, so the particle filters' random draws part ways with the offline run's.
BETA_RMS_DEG = 0.15
BETA_MAX_DEG = 0.6


def _snapshot_package(dest_root: Path) -> Path:
    """Sync estimator_rt's sources into ``dest_root/estimator_rt`` (mtimes kept), return ``dest_root``.

    The end-to-end runs import the package from this copy (``e2e_env``), not from the checkout:
    engineers editing the checkout during a run changed a kernel's source between the host's cache
    fill and the guest's import, and the guest then compiled it under emulation (warm-up 55 s
    instead of 0.5 s). Unchanged files keep their mtime, so the numba cache stays valid from one
    session to the next.
    """
    import shutil

    src, dst = REPO / "estimator_rt", dest_root / "estimator_rt"
    want = {p.relative_to(src) for p in src.rglob("*.py")}
    for rel in want:
        a, b = src / rel, dst / rel
        stamp = (a.stat().st_size, a.stat().st_mtime_ns)
        if not b.is_file() or (b.stat().st_size, b.stat().st_mtime_ns) != stamp:
            b.parent.mkdir(parents=True, exist_ok=True)
            shutil.copy2(a, b)
    for b in list(dst.rglob("*.py")):
        if b.relative_to(dst) not in want:
            b.unlink()
    return dest_root


@pytest.fixture(scope="module")
def e2e_env(vcan) -> dict[str, str]:
    """Variables of every end-to-end process: the package from its snapshot (``_snapshot_package``;
    PYTHONSAFEPATH keeps the working directory, the checkout, off ``sys.path``) and, in the guest,
    a numba cache folder named by the hash of all its sources.

    numba invalidates a cached kernel when its own file changes, not when a kernel it calls from
    another file does: the shared guest cache served the sideslip filter compiled against an older
    tyre model (offline |β̂| up to 13° instead of 1.9° on this drive). A folder per source state
    costs one host compile (~25 s) after each change; older folders are removed.
    """
    from estimator_rt.realtime import source_cache_dir
    from tools.vcan.kernel import cache_dir

    root = _snapshot_package(cache_dir() / "src")
    env = {"PYTHONPATH": str(root), "PYTHONSAFEPATH": "1"}
    if vcan.mode == "qemu":
        base = vcan.host_env()["NUMBA_CACHE_DIR"]
        env["NUMBA_CACHE_DIR"] = str(source_cache_dir(base, root / "estimator_rt"))
    return env


@pytest.fixture(scope="module")
def e2e_config(vcan, tmp_path_factory) -> Path:
    """config/default.yaml for the end-to-end runs, written next to the test's files.

    ``realtime.priority`` 0 and ``lock_memory`` false: the service at SCHED_FIFO starved candump
    and canplayer in the 2-CPU guest (the recorder dropped frames); the tests judge SocketCAN
    behaviour, not timing. In the guest ``loop.period_s`` is ``GUEST_PERIOD_S``. A summary line
    every 2 s goes to run.stderr for the failure message. Nothing else differs from the default,
    and the offline reference is computed with this same file.
    """
    import yaml

    src = REPO / "config" / "default.yaml"
    raw = yaml.safe_load(src.read_text())
    raw["vehicle"] = str((src.parent / raw["vehicle"]).resolve())
    raw["dbc"] = [str((src.parent / d).resolve()) for d in raw["dbc"]]
    raw["realtime"].update(priority=0, lock_memory=False)
    raw["loop"]["summary_period_s"] = 2.0
    if vcan.mode == "qemu":
        raw["loop"]["period_s"] = GUEST_PERIOD_S
        raw["realtime"]["cpus"] = [1]
    path = tmp_path_factory.mktemp("e2e_config") / "e2e.yaml"
    path.write_text(yaml.safe_dump(raw, sort_keys=False))
    return path


def _fill_numba_cache(config: Path, env: dict) -> None:
    """Run ``estimator-rt run`` on a ``virtual`` bus on the host until it is ticking, then stop it.

    Under ``vcan.host_env()`` this writes every kernel the service loads (estimator, codec, loop)
    into the guest's numba cache for the sources as they are now, so the guest loads instead of
    compiling them; offline alone would miss the loop's and the encoder's kernels.
    """
    import signal
    import subprocess
    import time

    argv = [sys.executable, "-m", "estimator_rt.cli", "run", "--config", str(config),
            "--interface", "virtual", "--channel", "numba-cache-fill"]
    proc = subprocess.Popen(argv, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    lines = []
    try:
        end = time.monotonic() + 300
        for line in proc.stderr:
            lines.append(line)
            if "running on virtual:" in line or time.monotonic() > end:
                break
        time.sleep(0.5)
        proc.send_signal(signal.SIGINT)
        rest, _ = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.wait()
    assert proc.returncode == 0, "".join(lines) + rest


@pytest.fixture(scope="module")
def offline_reference(vcan, drive, e2e_config, e2e_env):
    """Offline estimates of ``drive`` under ``e2e_config`` (the period the service ticks at), the
    numba cache filled for the guest first (``_fill_numba_cache``). Columns by name (``read_csv``)."""
    import os
    import subprocess

    from estimator_rt.offline import read_csv

    env = {**os.environ, **vcan.host_env(), **e2e_env}
    _fill_numba_cache(e2e_config, env)
    out = e2e_config.parent / "offline.csv"
    subprocess.run([sys.executable, "-m", "estimator_rt.cli", "offline", str(drive), "--config",
                    str(e2e_config), "--out", str(out)], env=env, check=True, capture_output=True)
    return read_csv(out)


def _e2e(vcan, drive, config, env, tmp_path, player):
    out = tmp_path / player
    argv = [sys.executable, str(SCENARIOS), "e2e", str(out), "--player", player, "--log", str(drive),
            "--config", str(config), "--ready-timeout", str(READY_TIMEOUT_S)]
    res = vcan.run(argv, out, READY_TIMEOUT_S + 120, env=env)
    summary = json.loads((out / "summary.json").read_text()) if (out / "summary.json").is_file() else {}
    stderr = (out / "run.stderr").read_text() if (out / "run.stderr").is_file() else ""
    print(f"\n{vcan.mode} e2e with {player}: boot {res.boot_s} s, whole run {res.wall_s:.1f} s wall, "
          f"service publishing after {summary.get('ready_s', float('nan')):.1f} s")
    print("".join(line for line in stderr.splitlines(keepends=True)
                  if "warm-up" in line or "stopped:" in line), end="")
    assert res.ok and "error" not in summary, res.describe() + f"\nsummary: {summary}\n--- service stderr\n" \
        + stderr[-3000:]
    return out, summary


def _check_bus(out: Path, drive: Path, offline: dict, summary: dict, period_s: float) -> dict:
    """Judge the recorded bus against the drive and the offline run at ``period_s``; returns the
    numbers for the report."""
    import cantools
    import numpy as np

    from estimator_rt.io.e2e import is_sealed

    db = cantools.database.load_file(str(REPO / "dbc" / "estimator_rt.dbc"))
    names = ("EST_Sideslip", "EST_Friction", "EST_FrictionState", "EST_Status", "EST_Health")
    est_ids = {db.get_message_by_name(n).frame_id: n for n in names}
    frames = _frames(out / "bus.log")
    est = [m for m in frames if m.arbitration_id in est_ids or 0x300 <= m.arbitration_id <= 0x30F]
    inputs = [m for m in frames if m not in est and _key(m) != (0x7FF, False, False, b"\0")]
    malformed = set()
    for f in summary["malformed"]:
        fid, payload = f.split("#")
        malformed.add(_key(can.Message(arbitration_id=int(fid, 16), is_extended_id=len(fid) > 3,
                                       is_remote_frame=payload == "R",
                                       data=b"" if payload == "R" else bytes.fromhex(payload))))
    # The player put every frame of the drive on the bus, in order; cansend's frames are the rest.
    played = [m for m in inputs if _key(m) not in malformed]
    assert [_key(m) for m in played] == [_key(m) for m in _frames(drive)]
    injected = [m for m in inputs if _key(m) in malformed]
    assert len(injected) == 3 * len(malformed)

    # Every output frame sealed, every counter +1 mod 16 from one frame of its kind to the next.
    assert all(is_sealed(bytes(m.data)) for m in est), "a frame with a bad checksum"
    for fid in est_ids:
        counters = np.array([m.data[1] & 0x0F for m in est if m.arbitration_id == fid])
        assert counters.size > 10 and np.all(np.diff(counters) % 16 == 1), f"{est_ids[fid]} counter skips"
    ids = [est_ids[m.arbitration_id] for m in est if m.arbitration_id in est_ids]
    side = [m for m in est if est_ids.get(m.arbitration_id) == "EST_Sideslip"]
    # One set per cycle: sideslip, friction and friction state follow each other in that order
    # (the status frames come after them in their cycle), and the status cycle counter advances by
    # exactly the number of sideslip frames sent between two status frames.
    every = ("EST_Sideslip", "EST_Friction", "EST_FrictionState")
    sf = [i for i in ids if i in every]
    assert all(sf[k::3] == [every[k]] * len(sf[k::3]) for k in range(3)), "every-cycle frames out of order"
    assert len(sf) % 3 == 0 or sf[-1] != "EST_FrictionState"
    status = [(k, db.decode_message("EST_Status", bytes(m.data))) for k, m in enumerate(est)
              if est_ids.get(m.arbitration_id) == "EST_Status"]
    side_index = np.array([k for k, m in enumerate(est) if est_ids.get(m.arbitration_id) == "EST_Sideslip"])
    for (k0, s0), (k1, s1) in zip(status, status[1:], strict=False):
        n_side = int(((side_index > k0) & (side_index <= k1)).sum())
        assert (s1["CycleCounter"] - s0["CycleCounter"]) % 65536 == n_side
    # Ticks run plus ticks counted missed cover the wall-clock time at the configured period
    # (guest clock on both sides: candump stamps and the service's deadlines).
    (_, first), (_, last) = status[0], status[-1]
    t_first = est[status[0][0]].timestamp
    t_last = est[status[-1][0]].timestamp
    missed = last["MissedDeadlines"] - first["MissedDeadlines"]
    ticks = (last["CycleCounter"] - first["CycleCounter"]) % 65536 + missed
    scheduled = (t_last - t_first) / period_s
    assert abs(ticks - scheduled) < 0.02 * scheduled + 5, (ticks, scheduled)

    # The malformed frames disturbed nothing: no bus error or fault at any time, and the service
    # received every frame of the drive plus exactly the malformed ones on its input IDs (the kernel
    # filters drop the unknown IDs), and rejected exactly those. Staleness is not judged here: the
    # guest stalls for > 50 ms (an input timeout) now and then with or without them.
    health = [db.decode_message("EST_Health", bytes(m.data), decode_choices=False) for m in est
              if est_ids.get(m.arbitration_id) == "EST_Health"]
    assert all(h["BusErrors"] == 0 and h["BusFault"] == 0 for h in health), "bus errors or faults"
    input_ids = {m.arbitration_id for m in played}
    on_inputs = sum(not m.is_extended_id and m.arbitration_id in input_ids for m in injected)
    stopped = re.search(r"stopped: .*frames (\d+) \((\d+) bad, (\d+) stale\), (\d+) values out of range, "
                        r"bus \w+, (\d+) bus errors, (\d+) unsent", (out / "run.stderr").read_text())
    assert stopped is not None, "no 'stopped:' summary in the service's log"
    # frames, bad, stale, values out of range, bus errors, unsent
    want = [len(played) + on_inputs, on_inputs, 0, 0, 0, 0]
    assert [int(g) for g in stopped.groups()] == want, stopped.group(0)

    # β̂ against the offline run, on the log's clock as the bus shows it: an estimate sent t after
    # the newest drive frame on the bus is at that frame's log time + t, but not past the next
    # frame's (the player itself falls behind its pace in the guest, by up to 1.8 s).
    bus_t = np.array([m.timestamp for m in played])
    log_t = np.array([m.timestamp for m in _frames(drive)])
    t_side = np.array([m.timestamp for m in side])
    j = np.clip(np.searchsorted(bus_t, t_side, side="right") - 1, 0, None)
    t_live = np.minimum(log_t[j] + np.maximum(t_side - bus_t[j], 0.0), np.r_[log_t[1:], np.inf][j])
    t_live[t_side < bus_t[0]] = -1.0  # before the drive: not compared
    dec = [db.decode_message("EST_Sideslip", bytes(m.data)) for m in side]
    beta_live = np.array([d["SideslipAngle"] for d in dec])
    valid_live = np.array([d["SideslipValid"] == 1 for d in dec])
    t_off = offline["t_s"]
    k = np.searchsorted(t_off, t_live, side="right") - 1
    inside = (k >= 0) & (t_live <= t_off[-1])
    ok = inside & valid_live
    ok[inside] &= offline["sideslip_valid"][k[inside]] == 1
    assert ok.sum() > 0.5 * inside.sum(), "β̂ valid in under half of the replay"
    beta_off = np.degrees(offline["beta"][k[ok]])
    err = beta_live[ok] - beta_off
    rms, worst = float(np.sqrt(np.mean(err ** 2))), float(np.abs(err).max())
    beta_range = float(np.abs(beta_off).max())
    print(f"β̂ live − offline over {ok.sum()} cycles: rms {rms:.3f}°, max {worst:.3f}° "
          f"(|β| up to {beta_range:.2f}°); {len(side)} cycles, {missed} missed, period {period_s * 1e3:g} ms")
    return {"rms_deg": rms, "max_deg": worst, "cycles": len(side), "missed": missed}


def _judge_beta(res: dict) -> None:
    """β̂ within ``BETA_RMS_DEG`` / ``BETA_MAX_DEG`` of offline, in the guest as on a host's vcan.

    In the guest the service misses ticks (thread CPU p99 10-60 ms per cycle under TCG on
    this shared 2-core VM) and drains frames late. It holds the bounds since the loop assigns frames
    to ticks by their receive stamps and the friction filter's gate needs a force 2σ above its
    noise: before, a late drain or a missed tick could open the gate on noise at 4 m/s, the filter
    claimed μ ≈ 0.12 on the front axle and β̂ parted from offline by up to 1.4° (measured
    2026-12-12, canplayer 0.245° rms, replay 1.09° rms). Offline runs with 5-15 % of their ticks
    skipped now agree with the unskipped run within 0.05° rms / 0.44° max, like a change of seed.
    """
    assert res["rms_deg"] < BETA_RMS_DEG and res["max_deg"] < BETA_MAX_DEG, (
        f"β̂ live − offline rms {res['rms_deg']:.3f}°, max {res['max_deg']:.3f}° over the bounds "
        f"{BETA_RMS_DEG}° / {BETA_MAX_DEG}° ({res['missed']} of {res['cycles'] + res['missed']} "
        f"ticks missed)")


def _period_s(config: Path) -> float:
    from estimator_rt.config import load_config

    return load_config(config).loop.period_s


@pytest.mark.flaky(reruns=1)  # a host busy with other work starves the emulated service
def test_service_on_vcan0_with_canplayer(vcan, drive, e2e_config, e2e_env, offline_reference, tmp_path):
    """Issue #4 item 3: canplayer → vcan0 → ``estimator-rt run`` → vcan0 → candump, judged by
    ``_check_bus``.

    What differs from the issue's wording, and why (guest runs of 2026-12-12 on this 2-core VM
    shared with other sessions, TCG emulation):

    - period ``GUEST_PERIOD_S`` = 20 ms in the guest, not 4 ms: one cycle costs p99 7-50 ms of
      thread CPU there (1.2 ms for estimator step + decode alone, the rest python-can, clocks and
      the host's load). The offline reference ticks at the same period, and the bus checks (ticks
      plus missed vs elapsed time, status counter vs frames) use it; their tolerances are unchanged.
    - ``realtime.priority`` 0 and no mlockall (``e2e_config``): at SCHED_FIFO 40 the service
      starved candump, which lost frames.
    - candump records into guest RAM with an 8 MiB socket queue (vcan_scenarios.py), and the guest
      kernel gives every socket 8 MiB (tools/vcan/initramfs.py): emulated readers stall for 100 ms
      and more; with ~300-frame queues the service lost 3100 of 5009 frames in one run.
    - in the guest the bus side (candump, player, cansend) runs on the first vCPU, the service on
      the second (``realtime.cpus``), so the emulated processes do not compete for one vCPU.
    - the package runs from a snapshot (``e2e_env``) whose numba cache the host fills just before
      (``_fill_numba_cache``): otherwise the guest compiled the kernels an engineer had just edited.
    - "does not disturb it" is judged by exact counts (every drive frame received, exactly the
      malformed frames on input IDs rejected, no bus error), not by input staleness, which the
      guest's stalls flip with or without the malformed frames.
    - β̂ bounds ``BETA_RMS_DEG`` / ``BETA_MAX_DEG`` as before, asserted in the guest too
      (``_judge_beta``).
    """
    out, summary = _e2e(vcan, drive, e2e_config, e2e_env, tmp_path, "canplayer")
    assert summary["service_rc"] == 0 and summary["player_rc"] == 0
    _judge_beta(_check_bus(out, drive, offline_reference, summary, _period_s(e2e_config)))


@pytest.mark.flaky(reruns=1)  # a host busy with other work starves the emulated service
def test_service_on_vcan0_with_estimator_rt_replay(vcan, drive, e2e_config, e2e_env, offline_reference,
                                                   tmp_path):
    """Issue #4 item 4: the same with ``estimator-rt replay --interface socketcan`` as the player."""
    out, summary = _e2e(vcan, drive, e2e_config, e2e_env, tmp_path, "replay")
    assert summary["service_rc"] == 0 and summary["player_rc"] == 0
    _judge_beta(_check_bus(out, drive, offline_reference, summary, _period_s(e2e_config)))
