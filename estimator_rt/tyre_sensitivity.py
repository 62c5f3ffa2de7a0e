"""The tyre sensitivity of ``bench accuracy``: the friction suite on a tyre whose peak slip moves with μ.

The default simulator tyre scales D alone with the road's μ (``sim.tyre``, p = 0): its peak slip
is the dry one on every road. Burckhardt's μ-slip curves put the peak slip at ∝ μ^0.53
(``sim.tyre.BURCKHARDT_MU_SLIP_EXPONENT``), which needs the wheel-deceleration ABS
(``sim.actuators``) to regulate on low μ. This module re-runs the friction suite (default
strategy only) and the sideslip filter's μ = 0.6 ramp (``limit_study.MEDIUM_MU_MANOEUVRE``) on
that simulator, with the filter's peaked tyre given the same p
(``PacejkaLateral.mu_slip_exponent``), and sets the figures beside the default run's: per
manoeuvre the claimed μ MAE, the availability, the share of claims off by more than 0.2 and the
step detection p90 (issue #9's figures, ``accuracy.friction_table``). ``abs_truth_table`` shows
what the two ABS logics do on the two tyres in the simulator's truth.
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .accuracy import friction_table, run_case, simulate_suite
from .config import Config, G, VehicleConfig
from .limit_study import MEDIUM_MU, MEDIUM_MU_MANOEUVRE, with_sideslip
from .report import WRONG_BY, fmt, markdown_table, percent, sideslip_metrics
from .sim.actuators import actuator_params
from .sim.drive import RECORD_COLUMNS, run_drive
from .sim.manoeuvres import MANOEUVRE_TABLE, driver_params, initial_state
from .sim.options import ChassisOptions
from .sim.simulate import DT_S
from .sim.tyre import BURCKHARDT_MU_SLIP_EXPONENT, peak_slip
from .sim.vehicle import vehicle_params

#: The simulator of the sensitivity: the μ^p tyre fitted to Burckhardt's curves, the ABS for it.
SENSITIVITY_CHASSIS = ChassisOptions(tyre_mu_slip_exponent=BURCKHARDT_MU_SLIP_EXPONENT,
                                     abs_mode="wheel_decel")


def sensitivity_config(cfg: Config) -> Config:
    """``cfg`` with the sideslip filter's peaked tyre on the same μ^p scaling as the simulator's."""
    pl = dataclasses.replace(cfg.vehicle.pacejka_lateral, mu_slip_exponent=BURCKHARDT_MU_SLIP_EXPONENT)
    return dataclasses.replace(cfg, vehicle=dataclasses.replace(cfg.vehicle, pacejka_lateral=pl))


def _by_manoeuvre(records: list, strategy: str) -> tuple[dict, dict]:
    """(manoeuvre → friction record, manoeuvre → step record) of one strategy."""
    rows = {r["manoeuvre"]: r for r in records if r.get("strategy") == strategy}
    steps = next(r["step_detection"] for r in records if "step_detection" in r)
    return rows, {r["manoeuvre"]: r for r in steps if r["strategy"] == strategy}


def _p90(steps: dict, name: str) -> str:
    if name not in steps:
        return "–"
    x = steps[name]["p90_s"]
    return "∞" if x == float("inf") else fmt(x)


def friction_sensitivity(cfg: Config, default_records: list, out_dir: Path, seed: int,
                         progress=print) -> tuple[str, list]:
    """The friction suite on ``SENSITIVITY_CHASSIS`` beside ``default_records`` (the default run's
    ``friction_table`` records, same seed); (markdown, records of the sensitivity run)."""
    strategy = cfg.friction.strategy
    names = [r["manoeuvre"] for r in default_records if r.get("strategy") == strategy]
    s_cfg = sensitivity_config(cfg)
    cases = simulate_suite(names, s_cfg, out_dir, seed, chassis=SENSITIVITY_CHASSIS)
    _md, records = friction_table(s_cfg, cases, progress, strategies=(strategy,), chassis=SENSITIVITY_CHASSIS)
    d_rows, d_steps = _by_manoeuvre(default_records, strategy)
    s_rows, s_steps = _by_manoeuvre(records, strategy)
    rows = []
    for name in names:
        d, s = d_rows[name], s_rows[name]
        pair = []
        for key, show in (("mae_claimed", fmt), ("wrong_fraction", percent)):
            pair.append((show(d["claimed_pooled"][key]), show(s["claimed_pooled"][key])))
        avail = (percent(d["mean_over_wheels"]["claimed_fraction"]),
                 percent(s["mean_over_wheels"]["claimed_fraction"]))
        rows.append([name, *pair[0], *avail, *pair[1], _p90(d_steps, name), _p90(s_steps, name)])
    header = ["manoeuvre", "μ MAE (claimed), default", "μ^p tyre", "claimed (availability), default",
              "μ^p tyre", f"claimed off > {WRONG_BY}, default", "μ^p tyre", "detection p90 [s], default",
              "μ^p tyre"]
    return markdown_table(header, rows), records


def ramp_sensitivity(cfg: Config, out_dir: Path, seed: int, progress=print) -> tuple[str, list]:
    """β on the μ = 0.6 ramp, default simulator and filter vs both on the μ^p tyre; the sideslip
    model as configured, μ from the friction filter and given."""
    records, cells = [], {}
    for tyre, sub, c, chassis in (("default", "default", cfg, None),
                                  ("μ^p tyre", "mu_p", sensitivity_config(cfg), SENSITIVITY_CHASSIS)):
        log, truth, _ = simulate_suite((MEDIUM_MU_MANOEUVRE,), c, out_dir / sub, seed,
                                       chassis=chassis)[MEDIUM_MU_MANOEUVRE]
        given = with_sideslip(c, mu_source="fixed", fixed_mu=MEDIUM_MU)
        for label, cc in (("friction filter (default)", c), (f"given, fixed {MEDIUM_MU}", given)):
            a, _ = run_case(log, truth, cc)
            m = sideslip_metrics(a)
            used = float(np.median(a.est["mu_rear_used"]))
            records.append({"tyre": tyre, "mu": label, "mu_used_median": used, **m})
            cell = f"{m['beta_rmse_deg']:.3f} / {m['beta_max_deg']:.3f} ({used:.2f})"
            cells.setdefault(label, []).append(cell)
            progress(f"  ramp μ = {MEDIUM_MU} {tyre:<9} {label}: β RMSE {m['beta_rmse_deg']:.3f}°")
    rows = [[cfg.sideslip.model, label, *pair] for label, pair in cells.items()]
    header = ["model", "μ in the filter", "default: β RMSE / MAX [deg] (median μ used)", "μ^p tyre"]
    return markdown_table(header, rows), records


#: The ABS figures' drive: a full stop from μ = 1 onto μ = 0.3 on both sides.
ABS_MANOEUVRE = "braking_mu_step_strong"
LOW_MU = 0.3


def abs_truth_table(vehicle: VehicleConfig) -> tuple[str, list]:
    """Simulator truth of ``ABS_MANOEUVRE`` (no noise, no disturbance) on the default tyre and ABS,
    the μ^p tyre with the default ABS, and ``SENSITIVITY_CHASSIS``: the wheels' slips and force
    use over the samples braking on μ = 0.3 above 2 m/s, front left / rear left."""
    m = MANOEUVRE_TABLE[ABS_MANOEUVRE]
    n = int(round(m.duration_s / DT_S)) + 1
    lon = vehicle.pacejka_longitudinal
    cases = (("p = 0, slip window (default)", ChassisOptions()),
             (f"p = {BURCKHARDT_MU_SLIP_EXPONENT}, slip window",
              dataclasses.replace(SENSITIVITY_CHASSIS, abs_mode="slip_window")),
             (f"p = {BURCKHARDT_MU_SLIP_EXPONENT}, wheel-deceleration ABS (sensitivity)",
              SENSITIVITY_CHASSIS))
    rows, records = [], []
    for label, ch in cases:
        rec = run_drive(vehicle_params(vehicle, ch), driver_params(m, ch), actuator_params(ch),
                        m.road.params(), initial_state(m, vehicle, ch), np.zeros((n, 2)), DT_S, n)
        d = {c: rec[:, i] for i, c in enumerate(RECORD_COLUMNS)}
        kappa_pk = -(LOW_MU ** ch.tyre_mu_slip_exponent) * peak_slip(lon.B, lon.C, lon.E)
        low = ((d["brake_torque_fl_n_m"] > 100.0) & (d["mu_max_fl"] < 0.5) & (d["mu_max_rl"] < 0.5)
               & (d["v_x_m_s"] > 2.0))
        r = {"case": label, "peak_slip": kappa_pk, "deceleration_g": float(np.mean(-d["a_x_m_s2"][low]) / G)}
        for w in ("fl", "rl"):
            slip = d[f"slip_{w}"][low]
            use = -d[f"f_x_{w}_n"][low] / (LOW_MU * d[f"f_z_{w}_n"][low])
            r[w] = {"median_slip": float(np.median(slip)), "p10_slip": float(np.percentile(slip, 10)),
                    "beyond_twice_peak": float(np.mean(slip < 2.0 * kappa_pk)),
                    "force_use": float(np.mean(use))}
        records.append(r)
        fl, rl = r["fl"], r["rl"]
        rows.append([label, f"{kappa_pk:.3f}", f"{fl['median_slip']:.3f} / {rl['median_slip']:.3f}",
                     f"{fl['p10_slip']:.3f} / {rl['p10_slip']:.3f}",
                     f"{percent(fl['beyond_twice_peak'])} / {percent(rl['beyond_twice_peak'])}",
                     f"{fl['force_use']:.3f} / {rl['force_use']:.3f}", f"{r['deceleration_g']:.3f} g"])
    header = ["tyre, ABS", f"peak slip on μ = {LOW_MU}", "median slip", "10th percentile slip",
              "beyond 2× peak slip", f"mean F_x/({LOW_MU}·F_z)", f"mean deceleration on μ = {LOW_MU}"]
    return markdown_table(header, rows), records


def sensitivity_report(cfg: Config, default_records: list, out_dir: Path, seed: int,
                       progress=print) -> tuple[str, dict]:
    """The three tables with their headings (markdown) and their records, for ``bench accuracy``;
    ``default_records`` are the default run's ``friction_table`` records of the same seed."""
    t_fric, r_fric = friction_sensitivity(cfg, default_records, out_dir, seed, progress)
    t_ramp, r_ramp = ramp_sensitivity(cfg, out_dir / "ramp", seed, progress)
    t_abs, r_abs = abs_truth_table(cfg.vehicle)
    p = SENSITIVITY_CHASSIS.tyre_mu_slip_exponent
    md = "\n\n".join([
        f"### Tyre sensitivity: simulator tyre μ^p (p = {p}) with the wheel-deceleration ABS, filter tyre "
        f"μ^p (p = {p}); friction, strategy {cfg.friction.strategy}, seed {seed}", t_fric,
        f"### Tyre sensitivity: sideslip on the μ = {MEDIUM_MU} ramp (seed {seed})", t_ramp,
        f"### Tyre sensitivity: the ABS on μ = {LOW_MU} ({ABS_MANOEUVRE}, simulator truth, front left / "
        "rear left)", t_abs])
    return md, {"friction": r_fric, "ramp": r_ramp, "abs_truth": r_abs}
