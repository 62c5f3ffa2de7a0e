"""The accuracy benchmark: the simulated manoeuvre suite through the estimator.

Tables shaped like the papers' own: sideslip-particle-filter-4ws Table 1 (manoeuvre ×
particle count → β RMSE and run time) and friction-particle-filter Table 1 (manoeuvre ×
strategy → μ MAE / MAX), the latter with the figures of issue #9 beside the paper's: MAE over
the samples the output claims as an estimate, the share of such samples (availability), the
share of them off by more than 0.2, the lower-bound share and its violations, the axle lower bound
from the combined force (``filters.axle_bound``) and its violations; then the μ step
detection times (p50 / p90) over STEP_SEEDS simulations of each μ-step manoeuvre.
"""

from __future__ import annotations

import dataclasses
import time
from pathlib import Path

import numpy as np

from .config import Config
from .offline import read_csv, replay_file
from .outputs import COLUMNS
from .report import (
    HIGH_MU,
    STEP_TOL,
    WHEELS,
    WRONG_BY,
    align,
    axle_bound_metrics,
    detection_percentiles,
    fmt,
    friction_metrics,
    markdown_table,
    percent,
    sideslip_metrics,
    step_detections,
)
from .sim import simulate
from .sim.options import ChassisOptions

SIDESLIP_MANOEUVRES = ("sine_steer", "sine_sweep", "steady_cornering", "cornering_braking")
FRICTION_MANOEUVRES = (
    "acceleration",
    "braking_mu_step_strong",
    "braking_mu_step_gentle",
    "braking_mu_step_low_high",
    "braking_mu_split",
    "straight",
)
#: Cornering without combined-slip modelling: the friction table shows them too (issue #9:
#: nothing may be claimed there); they are simulated for the sideslip table already.
FRICTION_CORNERING = ("sine_steer", "steady_cornering", "cornering_braking")
#: μ-step manoeuvres and the seeds each is simulated with for the detection-time percentiles.
STEP_MANOEUVRES = ("braking_mu_step_strong", "braking_mu_step_low_high")
STEP_SEEDS = (0, 1, 2, 3, 4)
PARTICLE_COUNTS = (10, 100, 1000)
STRATEGIES = ("fixed", "sampled")


def _estimates(result) -> dict[str, np.ndarray]:
    cols = {"t_s": result.t_s}
    cols.update({name: result.outputs[:, i] for i, name in enumerate(COLUMNS)})
    return cols


def run_case(log: Path, truth: dict[str, np.ndarray], cfg: Config):
    """Replay one log; returns (aligned estimates, µs of replay per tick)."""
    t0 = time.perf_counter()
    result = replay_file(log, cfg)
    us_per_tick = 1e6 * (time.perf_counter() - t0) / max(result.t_s.size, 1)
    return align(_estimates(result), truth), us_per_tick


def simulate_suite(names, cfg: Config, out_dir: Path, seed: int, chassis: ChassisOptions | None = None):
    """Simulate each manoeuvre once (noise on) on ``chassis`` (None: the simulator's defaults);
    returns name → (log path, truth columns, duration)."""
    cases = {}
    for name in names:
        sim = simulate(name, cfg.vehicle, out_dir, seed=seed, noise=True, chassis=chassis)
        truth = read_csv(sim.truth_path)
        cases[name] = (sim.log_path, truth, float(truth["t_s"][-1] - truth["t_s"][0]))
    return cases


def sideslip_table(cfg: Config, cases, counts=PARTICLE_COUNTS, progress=print) -> tuple[str, list]:
    rows, records = [], []
    for name in SIDESLIP_MANOEUVRES:
        log, truth, duration = cases[name]
        for n in counts:
            c = dataclasses.replace(cfg, sideslip=dataclasses.replace(cfg.sideslip, particles=n))
            run_case(log, truth, c)  # first run compiles and warms caches; time the second
            a, us = run_case(log, truth, c)
            m = sideslip_metrics(a)
            records.append({"manoeuvre": name, "particles": n, "duration_s": duration,
                            "us_per_tick": us, **m})
            rows.append([name, str(n), f"{duration:.1f}", f"{us * a.t_s.size / 1e6:.2f}", f"{us:.1f}",
                         f"{m['beta_rmse_deg']:.3f}", f"{m['beta_max_deg']:.3f}"])
            progress(f"  {name:<20} {n:>5} particles: β RMSE {m['beta_rmse_deg']:.3f}°")
    header = ["manoeuvre", "particles", "duration [s]", "replay time [s]", "µs per tick",
              "β RMSE [deg]", "β MAX [deg]"]
    return markdown_table(header, rows), records


def _over_wheels(reduce, per_wheel: dict, key: str) -> float:
    """``reduce`` over the wheels that have the figure (a wheel never claimed has none)."""
    values = [per_wheel[w][key] for w in WHEELS if np.isfinite(per_wheel[w][key])]
    return float(reduce(values)) if values else float("nan")


def _pooled(a) -> dict:
    """MAE and wrong share over the claimed samples of all wheels together."""
    err = np.concatenate([np.abs(a.est[f"mu_{w}"] - a.truth[f"mu_max_{w}"])[a.est[f"mu_state_{w}"] == 2]
                          for w in WHEELS])
    return {"n_claimed": int(err.size),
            "mae_claimed": float(err.mean()) if err.size else float("nan"),
            "wrong_fraction": float(np.mean(err > WRONG_BY)) if err.size else float("nan")}


def _with_strategy(cfg: Config, strategy: str) -> Config:
    return dataclasses.replace(cfg, friction=dataclasses.replace(cfg.friction, strategy=strategy))


def friction_table(cfg: Config, cases, progress=print, strategies=STRATEGIES,
                   chassis: ChassisOptions | None = None) -> tuple[str, list]:
    """The friction table, then the step-detection table (its drives simulated on ``chassis``);
    records of both for the JSON."""
    rows, records = [], []
    names = FRICTION_MANOEUVRES + tuple(n for n in FRICTION_CORNERING if n in cases)
    for name in names:
        log, truth, _ = cases[name]
        for strategy in strategies:
            a, _us = run_case(log, truth, _with_strategy(cfg, strategy))
            per_wheel = friction_metrics(a)
            agg = {k: _over_wheels(np.mean, per_wheel, k) for k in per_wheel["fl"]}
            mx = {k: _over_wheels(np.max, per_wheel, k)
                  for k in ("max", "max_claimed", "bound_violation_fraction")}
            pooled = _pooled(a)
            axles = axle_bound_metrics(a)
            records.append({"manoeuvre": name, "strategy": strategy, "per_wheel": per_wheel,
                            "mean_over_wheels": agg, "claimed_pooled": pooled, "axle_bound": axles})
            rows.append([name, strategy, fmt(agg["mae"]), fmt(mx["max"]),
                         fmt(pooled["mae_claimed"]), fmt(mx["max_claimed"]),
                         percent(agg["claimed_fraction"]), str(pooled["n_claimed"]),
                         percent(pooled["wrong_fraction"]),
                         percent(agg["claimed_fraction_high_mu"]), percent(agg["claimed_fraction_low_mu"]),
                         percent(agg["bound_fraction"]), fmt(agg["mean_bound"], 2),
                         percent(mx["bound_violation_fraction"]),
                         f"{fmt(axles['front']['mean_bound'], 2)} / {fmt(axles['rear']['mean_bound'], 2)}",
                         percent(max(axles[x]["violation_fraction"] for x in axles))])
            progress(f"  {name:<26} {strategy:<8}: claimed {100 * agg['claimed_fraction']:.1f} %, "
                     f"MAE claimed {pooled['mae_claimed']:.3f}, off > {WRONG_BY}: "
                     f"{percent(pooled['wrong_fraction'])}")
    header = ["manoeuvre", "strategy", "μ MAE (all)", "μ MAX (all)", "μ MAE (claimed)", "μ MAX (claimed)",
              "claimed (availability)", "claimed samples", f"claimed off > {WRONG_BY}",
              f"claimed on μ ≥ {HIGH_MU}", f"claimed on μ < {HIGH_MU}", "lower bound only",
              "mean lower bound", "bound > true μ (worst wheel)", "mean axle bound front / rear",
              "axle bound > true max(μ_L, μ_R) (worst axle)"]
    steps_md, step_records = step_table(cfg, cases, progress, strategies, chassis)
    records.append({"step_detection": step_records})
    return markdown_table(header, rows) + "\n\n" + steps_md, records


def _seconds(x: float) -> str:
    return "∞" if x == float("inf") else fmt(x)


def step_table(cfg: Config, cases, progress=print, strategies=STRATEGIES,
               chassis: ChassisOptions | None = None) -> tuple[str, list]:
    """μ step detection per manoeuvre and strategy over STEP_SEEDS runs (``report.step_detections``)."""
    rows, records = [], []
    for name in STEP_MANOEUVRES:
        log0, _, _ = cases[name]
        runs = []
        for seed in STEP_SEEDS:
            sim = simulate(name, cfg.vehicle, log0.parent / f"steps_seed{seed}", seed=seed, noise=True,
                           chassis=chassis)
            runs.append((sim.log_path, read_csv(sim.truth_path)))
        for strategy in strategies:
            found = []
            for log, truth in runs:
                a, _us = run_case(log, truth, _with_strategy(cfg, strategy))
                found += step_detections(a)
            excited = [f for f in found if f["excited"]]
            p50, p90 = detection_percentiles(f["delay_s"] for f in found)
            c50, c90 = detection_percentiles(f["claim_s"] for f in found)
            w50, w90 = detection_percentiles(f["withdrawn_s"] for f in found)
            n_det = sum(np.isfinite(f["delay_s"]) for f in found)
            n_claim = sum(np.isfinite(f["claim_s"]) for f in found)
            direction = ("up" if all(f["mu_after"] > f["mu_before"] for f in found) else
                         "down" if all(f["mu_after"] < f["mu_before"] for f in found) else "both")
            records.append({"manoeuvre": name, "strategy": strategy, "steps": found, "p50_s": p50,
                            "p90_s": p90, "claim_p50_s": c50, "claim_p90_s": c90,
                            "withdrawn_p50_s": w50, "withdrawn_p90_s": w90})
            rows.append([name, strategy, direction, str(len(found)), str(len(excited)), str(n_det),
                         *(_seconds(x) for x in (p50, p90)), str(n_claim),
                         *(_seconds(x) for x in (c50, c90, w50, w90))])
            progress(f"  steps {name:<26} {strategy:<8}: detected {n_det}/{len(found)}, "
                     f"p50 {p50:.3f} s, p90 {p90:.3f} s; new μ claimed {n_claim}")
    header = ["manoeuvre", "strategy", "step", "wheel steps", "excited after", "detected",
              "detection p50 [s]", "detection p90 [s]", "new μ claimed", "claimed p50 [s]",
              "claimed p90 [s]", "stale claim withdrawn p50 [s]", "withdrawn p90 [s]"]
    note = (f"μ steps over seeds {', '.join(map(str, STEP_SEEDS))}, percentiles over every wheel "
            "step (\"excited after\": wheels the gate let update after the step). Detected = the "
            f"new μ claimed (state 2) within {STEP_TOL}, or, for a step up, a published lower bound "
            "(state ≥ 1) of at least the midpoint of the old and new μ, whichever comes first; "
            "\"new μ claimed\" counts the claims alone. Undetected steps count as ∞ in the "
            "percentiles.")
    return note + "\n\n" + markdown_table(header, rows), records
