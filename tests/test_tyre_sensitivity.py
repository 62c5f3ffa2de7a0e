"""The tyre sensitivity of ``bench accuracy``: what it changes, and the table it builds."""

import dataclasses
from pathlib import Path

from estimator_rt import tyre_sensitivity as ts
from estimator_rt.config import Config
from estimator_rt.sim.options import ChassisOptions
from estimator_rt.sim.tyre import BURCKHARDT_MU_SLIP_EXPONENT


def test_sensitivity_changes_the_tyre_scaling_and_abs_only():
    default = ChassisOptions()
    changed = {f.name for f in dataclasses.fields(ChassisOptions)
               if getattr(ts.SENSITIVITY_CHASSIS, f.name) != getattr(default, f.name)}
    assert changed == {"tyre_mu_slip_exponent", "abs_mode"}
    assert ts.SENSITIVITY_CHASSIS.tyre_mu_slip_exponent == BURCKHARDT_MU_SLIP_EXPONENT == 0.53
    assert ts.SENSITIVITY_CHASSIS.abs_mode == "wheel_decel"
    cfg = Config()
    s = ts.sensitivity_config(cfg)
    assert s.vehicle.pacejka_lateral.mu_slip_exponent == 0.53
    assert cfg.vehicle.pacejka_lateral.mu_slip_exponent == 0.0
    pl = dataclasses.replace(s.vehicle.pacejka_lateral, mu_slip_exponent=0.0)
    assert dataclasses.replace(s, vehicle=dataclasses.replace(s.vehicle, pacejka_lateral=pl)) == cfg


def _records(strategy, mae, claimed, wrong, p90):
    names = ("braking_mu_split", "braking_mu_step_strong")
    rows = [{"manoeuvre": name, "strategy": strategy,
             "claimed_pooled": {"mae_claimed": m, "wrong_fraction": w},
             "mean_over_wheels": {"claimed_fraction": c}}
            for name, m, c, w in zip(names, mae, claimed, wrong, strict=True)]
    other = [{**r, "strategy": "fixed", "claimed_pooled": {"mae_claimed": 9.0, "wrong_fraction": 0.9}}
             for r in rows]
    steps = [{"manoeuvre": "braking_mu_step_strong", "strategy": strategy, "p90_s": p90},
             {"manoeuvre": "braking_mu_step_strong", "strategy": "fixed", "p90_s": 9.0}]
    return rows + other + [{"step_detection": steps}]


def test_friction_table_sets_the_sensitivity_run_beside_the_default(monkeypatch):
    cfg = Config()
    seen = {}

    def fake_suite(names, c, out_dir, seed, chassis=None):
        seen["suite"] = (tuple(names), c, chassis)
        return {}

    def fake_table(c, cases, progress, strategies, chassis):
        seen["table"] = (strategies, chassis)
        return "", _records(cfg.friction.strategy, (0.089, 0.056), (0.05, 0.345), (0.0, 0.016), float("inf"))

    monkeypatch.setattr(ts, "simulate_suite", fake_suite)
    monkeypatch.setattr(ts, "friction_table", fake_table)
    default = _records(cfg.friction.strategy, (0.054, 0.034), (0.133, 0.456), (0.0, 0.004), 0.276)
    md, _ = ts.friction_sensitivity(cfg, default, Path("unused"), 0)
    names, c, chassis = seen["suite"]
    assert names == ("braking_mu_split", "braking_mu_step_strong")
    assert chassis == ts.SENSITIVITY_CHASSIS and c == ts.sensitivity_config(cfg)
    assert seen["table"] == ((cfg.friction.strategy,), ts.SENSITIVITY_CHASSIS)
    lines = md.splitlines()
    assert lines[2] == "| braking_mu_split | 0.054 | 0.089 | 13.3 % | 5.0 % | 0.0 % | 0.0 % | – | – |"
    assert lines[3] == ("| braking_mu_step_strong | 0.034 | 0.056 | 45.6 % | 34.5 % | 0.4 % | 1.6 % "
                        "| 0.276 | ∞ |")
