"""The sideslip filter's μ floor (models.mu_floor) against its twin and the tyre it bounds."""

import math

import naive
import numpy as np
import pytest

from estimator_rt.config import VehicleConfig
from estimator_rt.models import params as P
from estimator_rt.models.mu_floor import axle_mu_floor

PV = P.vehicle_params(VehicleConfig())
LOADS = ((4000.0, 4000.0), (1800.0, 9800.0), (0.0, 7000.0), (6500.0, 2500.0))


def test_kernel_matches_twin_over_a_grid():
    for fz_l, fz_r in LOADS:
        for fy in (-9000.0, -2500.0, 0.0, 400.0, 7000.0, 14000.0):
            for fx in (-8000.0, -1500.0, 0.0, 900.0):
                assert axle_mu_floor(fy, fx, fz_l, fz_r, PV) == pytest.approx(
                    naive.axle_mu_floor(fy, fx, fz_l, fz_r, PV), rel=1e-12, abs=1e-15)


@pytest.mark.parametrize("fz_l, fz_r", LOADS)
@pytest.mark.parametrize("fx", [-6000.0, -1000.0, 0.0, 2000.0])
def test_at_the_floor_the_axle_tyre_peaks_at_the_demanded_force(fz_l, fz_r, fx):
    # The derivation: at μ = floor the axle's eq. (48) peak times the friction ellipse is |F_y|;
    # 1 % less μ cannot carry it, 1 % more can.
    fy = -6000.0
    mu = axle_mu_floor(fy, fx, fz_l, fz_r, PV)
    assert mu >= abs(fx) / (fz_l + fz_r)
    assert naive.axle_grip(fz_l, fz_r, fx, mu, PV) == pytest.approx(abs(fy), rel=1e-9)
    assert naive.axle_grip(fz_l, fz_r, fx, 0.99 * mu, PV) < abs(fy)
    assert naive.axle_grip(fz_l, fz_r, fx, 1.01 * mu, PV) > abs(fy)


def test_no_floor_without_load_or_with_a_bad_force():
    assert axle_mu_floor(5000.0, 0.0, 0.0, 0.0, PV) == 0.0
    assert axle_mu_floor(5000.0, 0.0, -100.0, -100.0, PV) == 0.0
    assert axle_mu_floor(math.nan, 0.0, 4000.0, 4000.0, PV) == 0.0
    assert axle_mu_floor(5000.0, math.inf, 4000.0, 4000.0, PV) == 0.0
    assert axle_mu_floor(5000.0, 0.0, math.nan, 4000.0, PV) == 0.0


def test_floor_grows_with_both_forces():
    fy = np.linspace(0.0, 12000.0, 25)
    floors = [axle_mu_floor(f, -2000.0, 4000.0, 4000.0, PV) for f in fy]
    assert np.all(np.diff(floors) > 0.0)
    assert axle_mu_floor(5000.0, -3000.0, 4000.0, 4000.0, PV) > axle_mu_floor(5000.0, 0.0, 4000.0, 4000.0, PV)


def test_wheel_mu_scale_matches_its_twin_and_carries_the_force():
    from estimator_rt.models.mu_floor import _wheel_mu_scale
    fz, fx = (3500.0, 4500.0), (-900.0, -3400.0)
    for fy in (1000.0, 4000.0, -6000.0):
        for mu, raised in (((0.3, 1.0), (False, True)), ((0.5, 0.5), (True, True)),
                           ((0.3, 0.9), (True, False))):
            got = _wheel_mu_scale(fy, *fz, *fx, *mu, *raised, PV)
            want = naive.wheel_mu_scale(fy, fz, fx, mu, raised, PV)
            assert got == pytest.approx(want, rel=1e-9), (fy, mu, raised)
            if got > 0:
                grip = sum(naive.wheel_grip(z, f, (got if r else 1.0) * m, PV)
                           for z, f, m, r in zip(fz, fx, mu, raised, strict=True))
                assert grip >= abs(fy) * (1 - 1e-9)
    assert _wheel_mu_scale(math.nan, *fz, *fx, 0.3, 1.0, True, True, PV) == 0.0
    assert _wheel_mu_scale(1000.0, *fz, *fx, 0.3, 1.0, False, False, PV) == 0.0
