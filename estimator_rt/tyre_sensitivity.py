"""The tyre sensitivity of ``bench accuracy``: the friction suite on a tyre whose peak slip moves with μ.

The default simulator tyre scales D alone with the road's μ (``sim.tyre``, p = 0): its peak slip
is the dry one on every road. Burckhardt's μ-slip curves put the peak slip at ∝ μ^0.53
(``sim.tyre.BURCKHARDT_MU_SLIP_EXPONENT``), which needs the wheel-deceleration ABS
(``sim.actuators``) to regulate on low μ. This module re-runs the friction suite (default
strategy only) and the sideslip filter's μ = 0.6 ramp (``limit_study.MEDIUM_MU_MANOEUVRE``) on
that simulator, with the filter's peaked tyre given the same p
(``PacejkaLateral.mu_slip_exponent``), and sets the figures beside the default run's: per
manoeuvre the claimed μ MAE, the availability, the share of claims off by more than 0.2 and the
step detection p90 (issue #9's figures, ``accuracy.friction_table``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np

from .accuracy import friction_table, run_case, simulate_suite
from .config import Config
from .limit_study import MEDIUM_MU, MEDIUM_MU_MANOEUVRE, with_sideslip
from .report import WRONG_BY, fmt, markdown_table, percent, sideslip_metrics
from .sim.options import ChassisOptions
from .sim.tyre import BURCKHARDT_MU_SLIP_EXPONENT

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
