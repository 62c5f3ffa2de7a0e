"""Microbenchmark of the filter steps: µs per step by filter and particle count.

Times each filter's public ``step_q`` / ``step_meas`` (the kernel plus its Python call) on a
steady cornering-and-braking input, after a warm-up that compiles the kernels, with
``time.perf_counter_ns`` around every step.
"""

import dataclasses
import time

import numpy as np

from ..config import Config
from ..models.params import FZ1_0, FZ2_0, vehicle_params
from . import friction_pf as fpf
from . import sideslip_pf as spf
from .friction_pf import FrictionPF
from .sideslip_pf import SideslipPF

_WARMUP_STEPS = 200


def _stats(ns: np.ndarray) -> tuple[float, float]:
    us = ns / 1000.0
    return float(np.median(us)), float(np.percentile(us, 99))


def cornering_q(cfg: Config) -> np.ndarray:
    """A steady left turn (15 m/s, δ1 = 0.03 rad, a_y* 2.5 m/s², r 0.17 rad/s), ``Q_*`` layout.

    All inputs valid, μ = 1, the axles at their static loads (k = 1) and each wheel at half its
    axle's static load, so both sideslip tyre models (``paper``, ``peaked``) do their full work.
    """
    p = vehicle_params(cfg.vehicle)
    q = np.zeros(spf.N_Q)
    q[spf.Q_U] = 15.0
    q[spf.Q_DELTA1] = 0.03
    q[spf.Q_MU1] = q[spf.Q_MU2] = 1.0
    q[spf.Q_MU_FL:spf.Q_MU_FL + 4] = 1.0
    q[spf.Q_AY] = 2.5
    q[spf.Q_R] = 0.17
    q[spf.Q_AY_OK] = q[spf.Q_R_OK] = 1.0
    q[spf.Q_DT] = cfg.loop.period_s
    q[spf.Q_K1] = q[spf.Q_K2] = 1.0
    q[spf.Q_FZ_FL:spf.Q_FZ_FL + 2] = 0.5 * p[FZ1_0]
    q[spf.Q_FZ_FL + 2:spf.Q_FZ_FL + 4] = 0.5 * p[FZ2_0]
    return q


def bench_filters(cfg: Config, particle_counts=(10, 100, 1000), n_steps: int = 5000) -> list[dict]:
    """Median and 99th-percentile step time [µs] of each filter at each particle count.

    Returns
    -------
    list of dict
        One row per (filter, particles): ``filter`` ("sideslip", the sideslip filter with
        the other tyre model, "friction", or the sideslip filter's normals refill),
        ``particles``, ``median_us``, ``p99_us``, ``n_steps``. The friction row is one step of
        all four wheels.
    """
    p = vehicle_params(cfg.vehicle)
    rows = []
    for n in particle_counts:
        ss = SideslipPF(dataclasses.replace(cfg.sideslip, particles=int(n)), p)
        ss.q[:] = cornering_q(cfg)
        other = "paper" if cfg.sideslip.model != "paper" else "peaked"
        ss_other = SideslipPF(dataclasses.replace(cfg.sideslip, particles=int(n), model=other), p)
        ss_other.q[:] = ss.q
        fr = FrictionPF(dataclasses.replace(cfg.friction, particles=int(n)), p)
        fr.meas[:, fpf.M_FX] = -4000.0
        fr.meas[:, fpf.M_SLIP] = -0.08
        fr.meas[:, fpf.M_FZ] = 5500.0
        fr.meas[:, fpf.M_OK] = 1.0
        fr.meas[:, fpf.M_AY] = 0.0
        fr.meas[:, fpf.M_SPEED] = 15.0  # braking straight at 15 m/s: the gate is open
        dt = cfg.loop.period_s
        times = np.empty(n_steps, dtype=np.int64)
        refills = np.empty(n_steps, dtype=np.int64)
        # The sideslip step finds its normals drawn, as in the live loop, which refills the
        # buffer in slack time; that refill is timed on its own.
        for name, fn, refill in (("sideslip", ss.step_q, ss.refill_normals),
                                 (f"sideslip (model: {other})", ss_other.step_q, ss_other.refill_normals),
                                 ("friction", lambda fr=fr, dt=dt: fr.step_meas(dt), None)):
            for _ in range(_WARMUP_STEPS):
                fn()
            for k in range(n_steps):
                if refill is not None:
                    t0 = time.perf_counter_ns()
                    refill()
                    refills[k] = time.perf_counter_ns() - t0
                t0 = time.perf_counter_ns()
                fn()
                times[k] = time.perf_counter_ns() - t0
            med, p99 = _stats(times)
            rows.append({"filter": name, "particles": int(n), "median_us": med, "p99_us": p99,
                         "n_steps": int(n_steps)})
            if refill is not None and name == "sideslip":
                med, p99 = _stats(refills)
                rows.append({"filter": "sideslip normals refill (slack time), for", "particles": int(n),
                             "median_us": med, "p99_us": p99, "n_steps": int(n_steps)})
    return rows
