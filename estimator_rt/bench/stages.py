"""Per-stage, whole-cycle, peer and replay-speed timings for ``estimator-rt bench`` (issue #5).

Every timing is ``time.perf_counter_ns`` around one call, over many calls after a warm-up that
compiles the kernels; medians and 99th percentiles are reported. The whole cycle is what the
live loop does per tick minus its wait: receive the tick's frames (sent beforehand onto a
python-can ``virtual`` channel from a simulated drive, so the receive never blocks), decode
them, step the estimator, encode and send EST_Sideslip, EST_Friction and EST_FrictionState (and
EST_Status and EST_Health every ``outputs.status_period_s``).
"""

from __future__ import annotations

import dataclasses
import math
import time
from pathlib import Path

import can
import numpy as np

from ..config import Config
from ..estimator import Estimator
from ..filters.bench import cornering_q
from ..filters.sideslip_pf import SideslipPF
from ..io.codec import load_codec
from ..io.status import new_status
from ..models.params import vehicle_params
from ..offline import read_log, replay_file
from ..slots import InputState
from . import peers

WARMUP = 200
#: Sideslip particle counts tried for the largest count inside 25 % of the period.
BUDGET_GRID = (10, 100, 200, 500, 1000, 2000, 5000, 10000, 20000, 50000)
BUDGET_SHARE = 0.25  #: issue #5: the whole cycle within 25 % of the period at p99


def stats_us(ns: np.ndarray) -> dict:
    """Median and p99 [µs] of per-call times [ns]."""
    us = np.asarray(ns, dtype=float) / 1e3
    return {"median_us": float(np.median(us)), "p99_us": float(np.percentile(us, 99)), "n": int(us.size)}


def time_calls(fn, n: int, warmup: int = WARMUP) -> np.ndarray:
    """Per-call ``perf_counter_ns`` of ``fn()`` over ``n`` calls after ``warmup`` calls."""
    for _ in range(warmup):
        fn()
    out = np.empty(n, dtype=np.int64)
    for k in range(n):
        t0 = time.perf_counter_ns()
        fn()
        out[k] = time.perf_counter_ns() - t0
    return out


def bench_peers(cfg: Config, counts, n_steps: int) -> list[dict]:
    """Ours and the three peers on ``cornering_q``; ratio = peer median / ours at that count.

    A peer whose package is missing gets a row with ``error`` instead of times.
    """
    p = vehicle_params(cfg.vehicle)
    q = cornering_q(cfg)
    rows = []
    ours_median = {}
    for n in counts:
        # The peers implement eq. (3), the paper's tyre: compare like with like.
        pf = SideslipPF(dataclasses.replace(cfg.sideslip, particles=int(n), model="paper"), p)
        pf.q[:] = q
        ours = stats_us(time_calls(pf.step_q, n_steps))
        ours_median[n] = ours["median_us"]
        rows.append({"filter": "ours (numba, model: paper)", "particles": int(n), **ours, "ratio": 1.0})
        c = pf.c
        makers = (("numpy vectorised", lambda n=n, c=c: peers.NumpySideslipPF(n, c, p)),
                  ("pfilter ParticleFilter", lambda n=n, c=c: peers.PfilterSideslip(n, c, p)))
        for name, make in makers:
            try:
                peer = make()
            except ImportError as exc:
                rows.append({"filter": name, "particles": int(n), "error": f"not installed: {exc}"})
                continue
            # The slow peers get fewer steps at large counts so the bench stays minutes, not hours.
            steps = max(200, min(n_steps, int(2e6 / max(n, 1))))
            s = stats_us(time_calls(lambda peer=peer: peer.step(q), steps, warmup=20))
            rows.append({"filter": name, "particles": int(n), **s, "ratio": s["median_us"] / ours_median[n]})
    try:
        ukf = peers.UkfSideslip(SideslipPF(cfg.sideslip, p).c, p, cfg.loop.period_s)
        s = stats_us(time_calls(lambda: ukf.step(q), min(n_steps, 5000), warmup=20))
        base = ours_median.get(cfg.sideslip.particles, ours_median[min(ours_median)])
        rows.append({"filter": "filterpy UnscentedKalmanFilter", "particles": 0, **s,
                     "ratio": s["median_us"] / base})
    except ImportError as exc:
        rows.append({"filter": "filterpy UnscentedKalmanFilter", "particles": 0,
                     "error": f"not installed: {exc}"})
    return rows


def _frames_per_tick(log_path: Path, period_s: float) -> list[list[can.Message]]:
    """The log's frames grouped by the tick that first sees them (offline's tick semantics)."""
    ticks: list[list[can.Message]] = []
    t_first = None
    for msg in read_log(log_path):
        if t_first is None:
            t_first = msg.timestamp
        k = int(np.ceil((msg.timestamp - t_first) / period_s))
        while len(ticks) <= k:
            ticks.append([])
        ticks[k].append(msg)
    return ticks


class CycleBench:
    """The live cycle without its wait, on a virtual channel fed from a simulated drive."""

    def __init__(self, cfg: Config, log_path: Path, channel: str = "estimator_rt_bench"):
        self.cfg = cfg
        self.ticks = _frames_per_tick(log_path, cfg.loop.period_s)
        self.decoder, self.encoder = load_codec(cfg)
        self.tx = can.Bus(interface="virtual", channel=channel)
        self.rx = can.Bus(interface="virtual", channel=channel)
        frames = zip(self.encoder.frames, self.encoder.extended, strict=True)
        self.out_messages = [can.Message(arbitration_id=fid, is_extended_id=ext, data=bytearray(pl.size))
                             for (fid, pl), ext in frames]
        self.out_views = [np.frombuffer(m.data, dtype=np.uint8) for m in self.out_messages]
        self.status = new_status()
        self.status_every = max(1, int(round(cfg.outputs.status_period_s / cfg.loop.period_s)))

    def close(self) -> None:
        self.tx.shutdown()
        self.rx.shutdown()

    def run(self, sideslip_particles: int | None = None, n_cycles: int = 5000) -> dict:
        """Stats of the whole cycle and of encode + send alone over ``n_cycles`` ticks."""
        cfg = self.cfg
        if sideslip_particles is not None:
            ss = dataclasses.replace(cfg.sideslip, particles=sideslip_particles)
            cfg = dataclasses.replace(cfg, sideslip=ss)
        est = Estimator(cfg, self.decoder.timeouts_s, self.decoder.mapped, self.decoder.quanta_si)
        state = InputState()
        decode, step, encode = self.decoder.decode, est.step, self.encoder.encode
        rx, tx, msgs, views, status = self.rx, self.tx, self.out_messages, self.out_views, self.status
        payloads = [pl for _fid, pl in self.encoder.frames]
        n_all, n_cycle = len(payloads), self.encoder.n_every_cycle
        period = cfg.loop.period_s
        cycle = np.empty(n_cycles, dtype=np.int64)
        enc_send = np.empty(n_cycles, dtype=np.int64)
        n_ticks = len(self.ticks)
        for k in range(-WARMUP, n_cycles):
            j = (k + WARMUP) % n_ticks
            for m in self.ticks[j]:
                tx.send(m)
            t_tick = (k + WARMUP) * period
            t0 = time.perf_counter_ns()
            while True:
                m = rx.recv(0.0)
                if m is None:
                    break
                decode(m.arbitration_id, m.data, t_tick, state, m.is_extended_id)
            out = step(state, t_tick)
            t1 = time.perf_counter_ns()
            with_status = k % self.status_every == 0
            encode(out, status, with_status)
            for i in range(n_all if with_status else n_cycle):
                views[i][:] = payloads[i]
                rx.send(msgs[i])
            t2 = time.perf_counter_ns()
            while tx.recv(0.0) is not None:
                pass
            if k >= 0:
                cycle[k] = t2 - t0
                enc_send[k] = t2 - t1
        return {"cycle": stats_us(cycle), "encode_send": stats_us(enc_send)}


def largest_particles(bench: CycleBench, n_cycles: int) -> tuple[int, list[dict]]:
    """Largest ``BUDGET_GRID`` sideslip count whose whole-cycle p99 ≤ 25 % of the period."""
    limit_us = BUDGET_SHARE * bench.cfg.loop.period_s * 1e6
    best, rows = 0, []
    for n in BUDGET_GRID:
        s = bench.run(n, max(300, min(n_cycles, int(4e6 / n))))["cycle"]
        rows.append({"particles": n, **s, "limit_us": limit_us})
        if s["p99_us"] > limit_us:
            break
        best = n
    return best, rows


def replay_speed(cfg: Config, log_path: Path, runs: int = 3) -> dict:
    """Offline replay of a log: wall time (the fastest of ``runs``, as the per-stage figures take
    medians: one run on this shared VM varied 136–182× in one session) and the multiple of real
    time it ran at."""
    wall = math.inf
    for _ in range(runs):
        t0 = time.perf_counter()
        result = replay_file(log_path, cfg)
        wall = min(wall, time.perf_counter() - t0)
    span = float(result.t_s[-1] - result.t_s[0])
    return {"log_s": span, "wall_s": wall, "times_real_time": span / wall, "ticks": int(result.t_s.size)}
