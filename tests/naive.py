"""Slow, plain-Python twins of the numba kernels, written from the papers' equations.

Each function mirrors one kernel of ``estimator_rt`` without numba, loops kept explicit and
indices spelled out, so a test can compare the two (also under ``NUMBA_DISABLE_JIT=1``).
"""

import math

import numpy as np

from estimator_rt.models import params as P

# ------------------------------------------------------------------ models


def saturating_linear(alpha, c_y, f_max):
    """Eq. (3), sideslip-particle-filter-4ws."""
    if abs(alpha) <= f_max / c_y:
        return c_y * alpha
    return math.copysign(f_max, alpha)


def tmsimple_fx(kappa, fz, mu, p):
    """TMsimple Y = K sin(B(1 − e^{−|X|/A})) sgn X with the μ-scaled characteristic values."""
    if fz <= 0 or mu <= 0:
        return 0.0
    y_max = mu * fz * max(1.0 + p[P.TM_DEGRESSION] * (fz - p[P.FZ_NOM]), 0.1)
    y_inf = p[P.TM_SLIDE_RATIO] * y_max
    dy0 = p[P.TM_SLOPE] * fz
    K = y_max
    B = math.pi - math.asin(y_inf / y_max)
    A = K * B / dy0
    return math.copysign(K * math.sin(B * (1 - math.exp(-abs(kappa) / A))), kappa) if kappa != 0 else 0.0


def single_track(v, r, u, d1, d2, fx1, fx2, mu1, mu2, p, k1=1.0, k2=1.0):
    """(v̇, ṙ, a_y*), eqs. (1)–(3) of sideslip-particle-filter-4ws; k_i scales axle i with its load."""
    a1, a2 = p[P.A1], p[P.A2]
    alpha1 = d1 - math.atan((v + r * a1) / u)
    alpha2 = d2 - math.atan((v - r * a2) / u)
    fy1 = saturating_linear(alpha1, k1 * p[P.C_Y1], mu1 * k1 * p[P.FZ1_0])
    fy2 = saturating_linear(alpha2, k2 * p[P.C_Y2], mu2 * k2 * p[P.FZ2_0])
    lat1 = fx1 * math.sin(d1) + fy1 * math.cos(d1)
    lat2 = fx2 * math.sin(d2) + fy2 * math.cos(d2)
    m = p[P.MASS]
    a_y = (lat1 + lat2) / m
    return a_y - u * r, (lat1 * a1 - lat2 * a2) / p[P.J_Z], a_y


def shape_b(mu, p):
    """B/μ^p: the slip angle axis scaled by μ^p (generalised similarity); B where μ is not > 0."""
    return p[P.PL_B] / mu ** p[P.PL_MU_P] if mu > 0 else p[P.PL_B]


def mf_lateral(alpha, fz, mu, p):
    """Eq. (48), sideslip-kalman-thesis, scaled to a peak of μ·F_zN at the nominal load F_zN, at
    a slip angle scaled by μ^p."""
    if not (fz > 0 and mu > 0):
        return 0.0
    d = mu * (p[P.PL_A1] * fz + p[P.PL_A2]) / p[P.PL_MU_N] * fz
    if d <= 0:
        return 0.0
    bx = shape_b(mu, p) * alpha
    return d * math.sin(p[P.PL_C] * math.atan(bx - p[P.PL_E] * (bx - math.atan(bx))))


def axle_lateral(alpha, fz_l, fz_r, fx, mu, p):
    """Both wheels' eq. (48) forces, times the friction ellipse √(1 − (F_x / μF_z)²)."""
    fx_max = mu * (fz_l + fz_r)
    if not fx_max > 0:
        return 0.0
    return (mf_lateral(alpha, fz_l, mu, p) + mf_lateral(alpha, fz_r, mu, p)) * math.sqrt(
        max(1.0 - (fx / fx_max) ** 2, 0.0))


_f = np.float32


def atan_f32(x):
    """Cephes ``atanf`` (S. L. Moshier, Cephes 2.8), every operation on np.float32 scalars."""
    x = _f(x)
    a = abs(x)
    if a > _f(2.414213562373095):
        y0, t = _f(0.5 * math.pi), _f(-1.0) / a
    elif a > _f(0.4142135623730950):
        y0, t = _f(0.25 * math.pi), (a - _f(1.0)) / (a + _f(1.0))
    else:
        y0, t = _f(0.0), a / _f(1.0)
    z = t * t
    y = y0 + ((((_f(8.05374449538e-2) * z + _f(-1.38776856032e-1)) * z + _f(1.99777106478e-1)) * z
               + _f(-3.33329491539e-1)) * z * t + t)
    return -y if x < 0 else y


def sin_f32(x):
    """Cephes ``sinf``: octant by 4/π, Cody–Waite reduction, sin or cos polynomial, np.float32."""
    x = _f(x)
    a = abs(x)
    j = int(np.floor(a * _f(1.27323954473516)))
    j += j & 1
    y = _f(j)
    j %= 8
    neg = (x < 0) != (j > 3)
    j = j - 4 if j > 3 else j
    z = ((a - y * _f(0.78515625)) - y * _f(2.4187564849853515625e-4)) - y * _f(3.77489497744594108e-8)
    zz = z * z
    if j > 1:
        res = ((_f(2.443315711809948e-5) * zz + _f(-1.388731625493765e-3)) * zz + _f(4.166664568298827e-2)) \
            * zz * zz - _f(0.5) * zz + _f(1.0)
    else:
        res = ((_f(-1.9515295891e-4) * zz + _f(8.3321608736e-3)) * zz + _f(-1.6666654611e-1)) * zz * z + z
    return -res if neg else res


def mf_shape_f32(alpha, p, mu=1.0):
    """sin(C atan(Bα − E(Bα − atan Bα))) of eq. (48) in float32, as the sideslip filter evaluates it,
    with B/μ^p rounded to float32 from float64."""
    b, c, e = _f(shape_b(mu, p)), _f(p[P.PL_C]), _f(p[P.PL_E])
    bx = b * _f(alpha)
    return sin_f32(c * atan_f32(bx - e * (bx - atan_f32(bx))))


def wheel_grip(fz, fx, mu, p):
    """D(F_z, μ)·√(1 − (F_x / μF_z)²): one wheel's eq. (48) force over its shape factor."""
    if not (fz > 0 and mu > 0):
        return 0.0
    d = max(mu * (p[P.PL_A1] * fz + p[P.PL_A2]) / p[P.PL_MU_N] * fz, 0.0)
    return d * math.sqrt(max(1.0 - (fx / (mu * fz)) ** 2, 0.0))


def axle_grip(fz_l, fz_r, fx, mu, p):
    """Both wheels' grip on one μ with F_x split by load: the axle's friction ellipse."""
    fz = fz_l + fz_r
    share = fz_l / fz if fz > 0 else 0.5
    return wheel_grip(fz_l, fx * share, mu, p) + wheel_grip(fz_r, fx * (1 - share), mu, p)


def wheel_mu_scale(fy, fz, fx, mu, raised, p):
    """Least s with Σ wheel_grip(F_z,i, F_x,i, s_i μ_i) ≥ |F_y|, s_i = s on the raised wheels, else 1,
    by plain bisection on [0, 100]; 0 where F_y or F_x is not finite or no raised wheel has grip."""
    if not all(math.isfinite(f) for f in (fy, *fx)):
        return 0.0
    if not any(r and z > 0 and m > 0 for r, z, m in zip(raised, fz, mu, strict=True)):
        return 0.0

    def grip(s):
        return sum(wheel_grip(z, f, (s if r else 1.0) * m, p)
                   for z, f, m, r in zip(fz, fx, mu, raised, strict=True))

    lo, hi = 0.0, 100.0
    for _ in range(200):
        mid = 0.5 * (lo + hi)
        lo, hi = (lo, mid) if grip(mid) >= abs(fy) else (mid, hi)
    return hi


def wheel_mu(conf, mu_hat, mu_lo, fx, fz, conf_track, mu_track, conf_other, mu_other, mu_fixed, margin):
    """``estimator._wheel_mu``: own μ̂ if confident; else the confident track's (front wheel ahead)
    μ̂ unless μ_lo > it + margin; else the confident neighbour's μ̂ unless max(μ_lo, |F_x|/F_z) >
    that μ̂ + margin; else (or with no confident neighbour) the fixed μ."""
    if conf:
        return mu_hat
    if conf_track and not (not math.isnan(mu_lo) and mu_lo - mu_track > margin):
        return mu_track
    if not conf_other:
        return mu_fixed
    evidence = [v for v in (mu_lo, abs(fx) / fz if fz > 0 else 0.0) if not math.isnan(v)]
    return mu_fixed if any(v - mu_other > margin for v in evidence) else mu_other


def axle_mu_floor(fy, fx, fz_l, fz_r, p):
    """Least μ with axle_grip(μ) ≥ |F_y|: μ² D1² − D1² F_x²/F_z² = F_y², D1 the μ = 1 peak sum."""
    if not (math.isfinite(fy) and math.isfinite(fx)):
        return 0.0
    d1 = sum(max((p[P.PL_A1] * fz + p[P.PL_A2]) / p[P.PL_MU_N] * fz, 0.0) if fz > 0 else 0.0
             for fz in (fz_l, fz_r))
    fz = fz_l + fz_r
    if not (d1 > 0 and fz > 0):
        return 0.0
    return math.sqrt(fy**2 / d1**2 + (fx / fz) ** 2)


def sideslip_mu_used(mu_source, margin, q, p):
    """(μ front, μ rear) of ``estimator._axle_mu``: the source's μ, at least margin × the floor of
    the steady-state axle forces (m a_y* a2 − M_x)/l, (m a_y* a1 + M_x)/l in the wheel plane (M_x the
    left / right F_x yaw moment ``Q_MZ``); no floor if a_y is invalid."""
    from estimator_rt.filters import sideslip_pf as S

    out = []
    mz = q[S.Q_MZ]
    for axle, (share, sign, d, fx) in enumerate(((p[P.A2], -1.0, q[S.Q_DELTA1], q[S.Q_FX1]),
                                                  (p[P.A1], 1.0, q[S.Q_DELTA2], q[S.Q_FX2]))):
        mu = mu_source[axle]
        if margin > 0 and q[S.Q_AY_OK] > 0.5:
            fy_body = (p[P.MASS] * q[S.Q_AY] * share + sign * mz) / p[P.WHEELBASE]
            fy = (fy_body - fx * math.sin(d)) / math.cos(d)
            fz = q[S.Q_FZ_FL + 2 * axle:S.Q_FZ_FL + 2 * axle + 2]
            mu = max(mu, margin * axle_mu_floor(fy, fx, fz[0], fz[1], p))
        out.append(mu)
    return tuple(out)


def sideslip_axle_fy(q, p):
    """The floor's steady-state wheel-plane axle forces (F_y1, F_y2) of ``sideslip_mu_used``."""
    from estimator_rt.filters import sideslip_pf as S

    out = []
    for share, sign, d, fx in ((p[P.A2], -1.0, q[S.Q_DELTA1], q[S.Q_FX1]),
                               (p[P.A1], 1.0, q[S.Q_DELTA2], q[S.Q_FX2])):
        fy_body = (p[P.MASS] * q[S.Q_AY] * share + sign * q[S.Q_MZ]) / p[P.WHEELBASE]
        out.append((fy_body - fx * math.sin(d)) / math.cos(d))
    return out


def track_yaw_moment(fx, d1, d2, p):
    """Σ −y_i F_x,i cos δ_i over the wheels at y_i = ±t_i/2 (y left); an axle with a NaN force gives 0."""
    m = 0.0
    for axle, (half, d) in enumerate(((0.5 * p[P.TRACK_F], d1), (0.5 * p[P.TRACK_R], d2))):
        left, right = fx[2 * axle], fx[2 * axle + 1]
        if math.isfinite(left) and math.isfinite(right):
            m += -half * left * math.cos(d) + half * right * math.cos(d)
    return m


def single_track_peaked_f32(v, r, u, d1, d2, fx1, fx2, mu1, mu2, fz, p, mz=0.0, fxw=None, muw=None):
    """``single_track_peaked`` as the sideslip filter computes it: the atan arguments (v ± a r)/u
    rounded to float32, slip angles and shape factors in float32 (``mf_shape_f32``), the rest float64;
    ``mz`` [N·m] the yaw moment of unequal left / right F_x added to J_z ṙ; ``fxw``, ``muw`` the
    per-wheel F_x and μ of the filter's grip (None: the axle's F_x split by load on the axle μ)."""
    a1, a2 = p[P.A1], p[P.A2]
    inv_u = 1.0 / u
    alpha1 = _f(d1) - atan_f32(_f((v + a1 * r) * inv_u))
    alpha2 = _f(d2) - atan_f32(_f((v - a2 * r) * inv_u))
    if fxw is None:
        g1, g2 = axle_grip(fz[0], fz[1], fx1, mu1, p), axle_grip(fz[2], fz[3], fx2, mu2, p)
    else:
        g1, g2 = (sum(wheel_grip(fz[k], fxw[k], muw[k], p) for k in ks) for ks in ((0, 1), (2, 3)))
    fy1 = g1 * float(mf_shape_f32(alpha1, p, mu1))
    fy2 = g2 * float(mf_shape_f32(alpha2, p, mu2))
    lat1 = fx1 * math.sin(d1) + fy1 * math.cos(d1)
    lat2 = fx2 * math.sin(d2) + fy2 * math.cos(d2)
    a_y = (lat1 + lat2) / p[P.MASS]
    return a_y - u * r, (lat1 * a1 - lat2 * a2 + mz) / p[P.J_Z], a_y


def single_track_peaked(v, r, u, d1, d2, fx1, fx2, mu1, mu2, fz, p):
    """(v̇, ṙ, a_y*), eqs. (1), (2) of sideslip-particle-filter-4ws with the peaked axle tyre."""
    a1, a2 = p[P.A1], p[P.A2]
    alpha1 = d1 - math.atan((v + r * a1) / u)
    alpha2 = d2 - math.atan((v - r * a2) / u)
    lat1 = fx1 * math.sin(d1) + axle_lateral(alpha1, fz[0], fz[1], fx1, mu1, p) * math.cos(d1)
    lat2 = fx2 * math.sin(d2) + axle_lateral(alpha2, fz[2], fz[3], fx2, mu2, p) * math.cos(d2)
    a_y = (lat1 + lat2) / p[P.MASS]
    return a_y - u * r, (lat1 * a1 - lat2 * a2) / p[P.J_Z], a_y


def euler_step(v, r, u, d1, d2, fx1, fx2, mu1, mu2, dt, p, k1=1.0, k2=1.0):
    vd, rd, _ = single_track(v, r, u, d1, d2, fx1, fx2, mu1, mu2, p, k1, k2)
    return v + dt * vd, r + dt * rd


def roll_corrected_ay(a_y, p):
    """Eq. (6): a_y* = a_y / cos φ − g tan φ with φ from the roll gradient."""
    phi = p[P.ROLL_GRADIENT] * a_y
    return a_y / math.cos(phi) - p[P.GRAVITY] * math.tan(phi)


def pitch_corrected_ax(a_x, p):
    """a_x* = (a_x + g sin θ) / cos θ with θ = −(m h / K_θ) a_x (models/pitch.py)."""
    theta = -p[P.PITCH_GRADIENT] * a_x
    return (a_x + p[P.GRAVITY] * math.sin(theta)) / math.cos(theta)


def body_mode(drive, gain, omega, zeta, dt):
    """Angles of x'' = ω²(gain·drive − x) − 2ζωx' over a drive sequence (semi-implicit Euler)."""
    x, xd, out = gain * drive[0], 0.0, [gain * drive[0]]
    for a in drive[1:]:
        xd += dt * (omega**2 * (gain * a - x) - 2.0 * zeta * omega * xd)
        x += dt * xd
        out.append(x)
    return np.array(out)


def wheel_loads(a_x, a_y, p):
    """Thesis eq. (49)."""
    m, h, d, l = p[P.MASS], p[P.CG_HEIGHT], p[P.ROLL_AXIS_HEIGHT], p[P.WHEELBASE]
    kphi = p[P.K_PHI1] + p[P.K_PHI2]
    z10 = m * 9.80665 * p[P.A2] / l
    z20 = m * 9.80665 * p[P.A1] / l
    dz = -m * a_x * h / l
    df1 = m / p[P.TRACK_F] * (p[P.A2] / l * d + p[P.K_PHI1] * (h - d) / kphi) * a_y
    df2 = m / p[P.TRACK_R] * (p[P.A1] / l * d + p[P.K_PHI2] * (h - d) / kphi) * a_y
    fz = [0.5 * (z10 + dz) - df1, 0.5 * (z10 + dz) + df1, 0.5 * (z20 - dz) - df2, 0.5 * (z20 - dz) + df2]
    return np.array([max(f, 0.0) for f in fz])


def wheel_force(drive, brake, omega, omega_prev, dt, fz, p):
    """Friction paper eq. (4)."""
    sgn = float(np.sign(omega))
    omega_dot = (omega - omega_prev) / dt if dt > 0 else 0.0
    m_d = drive - brake * sgn
    m_r = p[P.F_R] * fz * p[P.R_S] * sgn
    return (m_d - m_r - p[P.I_W] * omega_dot) / p[P.R_S]


def corrected_wheel_speeds(w, r, d1, d2, hy1, hy2, p):
    """Thesis §6.2, solved exactly for u from w = h_x cos δ + h_y sin δ."""
    out = []
    for i in range(4):
        d = d1 if i < 2 else d2
        hy = hy1 if i < 2 else hy2
        if math.isnan(hy):
            hy = w[i] * math.sin(d)
        t = p[P.TRACK_F] if i < 2 else p[P.TRACK_R]
        y = t / 2 if i % 2 == 0 else -t / 2
        out.append((w[i] - hy * math.sin(d)) / math.cos(d) + r * y)
    return np.array(out)


def wheel_candidate(u_wheel, valid, driven, braking):
    """(candidate, slip_biased); slip_biased is formed apart from the candidate's branches, as the
    rule reads: braking, or some wheel driven (valid speed or not) and every valid wheel driven."""
    vals = [u_wheel[i] for i in range(4) if valid[i]]
    if not vals:
        return math.nan, False
    all_driven = not braking and any(driven) and all(driven[i] for i in range(4) if valid[i])
    slip_biased = bool(braking or all_driven)
    if braking:
        return max(vals), slip_biased
    if any(driven[i] for i in range(4) if valid[i]):
        free = [u_wheel[i] for i in range(4) if valid[i] and not driven[i]]
        return (sum(free) / len(free) if free else min(vals)), slip_biased
    if len(vals) >= 3:
        s = sorted(vals)
        return sum(s[1:-1]) / (len(s) - 2), slip_biased
    return sum(vals) / len(vals), slip_biased


# ------------------------------------------------------------------ simulator actuators


class ActuatorTwin:
    """ABS / TCS / drivetrain logic of sim/actuators.py, in plain python, both ABS modes.

    "slip_window" is the textbook two-threshold logic spelled out branch by branch; "wheel_decel"
    releases when the rim decelerates faster than the car by ``abs_wheel_decel_m_s2`` (or below
    the backstop slip) and re-applies at ``abs_reapply_slip_fraction`` of the slip at release.
    """

    def __init__(self, ch, wheel_radius_m):
        self.ch, self.rw, self.drive, self.tcs = ch, wheel_radius_m, 0.0, 1.0
        self.mode, self.tb, self.omega, self.kref = [0] * 4, [0.0] * 4, [0.0] * 4, [0.0] * 4

    def _abs_mode(self, i, mode, kappa, omega, ax_lagged, dt):
        ch = self.ch
        if ch.abs_mode == "slip_window":
            if mode == 0 and kappa < ch.abs_slip_release:
                return 1
            if mode == 1 and kappa > ch.abs_slip_reapply:
                return 2
            if mode == 2 and kappa < ch.abs_slip_release:
                return 1
            return mode
        excess = ax_lagged - (omega - self.omega[i]) * self.rw / dt
        if mode != 1 and (excess > ch.abs_wheel_decel_m_s2 or kappa < ch.abs_slip_release):
            self.kref[i] = kappa
            return 1
        if mode == 1 and kappa > ch.abs_reapply_slip_fraction * self.kref[i]:
            return 2
        return mode

    def step(self, drive_cmd, brake_cmd, vx, kappa, omega, ax_lagged, dt):
        ch = self.ch
        self.drive += dt / ch.drive_lag_s * (drive_cmd - self.drive)
        front = {"fwd": 1.0, "rwd": 0.0, "awd": 0.5}[ch.drivetrain]
        shares = [front, front, 1 - front, 1 - front]
        driven = max([kappa[i] for i in range(4) if shares[i] > 0], default=-1.0)
        if driven > ch.tcs_slip_cut:
            self.tcs = max(self.tcs - ch.tcs_cut_rate_1_s * dt, 0.0)
        elif driven < ch.tcs_slip_restore:
            self.tcs = min(self.tcs + ch.tcs_restore_rate_1_s * dt, 1.0)
        td = [0.5 * s * self.drive * self.tcs for s in shares]
        for i in range(4):
            share = ch.brake_front_share if i < 2 else 1 - ch.brake_front_share
            demand = 0.5 * share * brake_cmd
            mode, tb = self.mode[i], self.tb[i]
            if vx <= ch.abs_min_speed_m_s or demand <= 0:
                mode = 0
            else:
                mode = self._abs_mode(i, mode, kappa[i], omega[i], ax_lagged, dt)
            self.omega[i] = omega[i]
            if mode == 1:
                tb = max(tb - ch.abs_release_rate_n_m_s * dt, 0.0)
            elif mode == 2:
                tb = min(tb + ch.abs_apply_rate_n_m_s * dt, demand)
                mode = 0 if tb >= demand else 2
            else:
                tb = float(np.clip(demand, tb - ch.brake_rate_n_m_s * dt, tb + ch.brake_rate_n_m_s * dt))
            self.mode[i], self.tb[i] = mode, tb
        return td, list(self.tb)


# ------------------------------------------------------------------ random numbers and resampling


class XorShift128:
    """The filters' generator in Python integers (Marsaglia 2003, shifts 23, 17, 26)."""

    M = (1 << 64) - 1

    def __init__(self, state):
        self.s = [int(state[0]), int(state[1])]

    def next_u64(self):
        s1, s0 = self.s
        s1 ^= (s1 << 23) & self.M
        s1 ^= s1 >> 17
        s1 ^= s0 ^ (s0 >> 26)
        self.s = [s0, s1]
        return s1

    def uniform(self):
        return (self.next_u64() >> 11) / 2.0**53

    # Ziggurat, Doornik 2005 (ZIGNOR) with Marsaglia & Tsang's 128 blocks.
    ZIG_R = 3.442619855899
    ZIG_V = 9.91256303526217e-3

    @classmethod
    def zig_tables(cls):
        x = [0.0] * 129
        f = math.exp(-0.5 * cls.ZIG_R**2)
        x[0] = cls.ZIG_V / f
        x[1] = cls.ZIG_R
        for i in range(2, 128):
            x[i] = math.sqrt(-2 * math.log(cls.ZIG_V / x[i - 1] + f))
            f = math.exp(-0.5 * x[i] ** 2)
        return x, [x[i + 1] / x[i] for i in range(128)]

    def normal(self):
        x_tab, ratio = self.zig_tables()
        while True:
            b = self.next_u64()
            i = b & 0x7F
            u = 2 * ((b >> 11) / 2.0**53) - 1
            if abs(u) < ratio[i]:
                return u * x_tab[i]
            if i == 0:  # tail beyond R (Marsaglia 1964)
                while True:
                    x = math.log(1 - self.uniform()) / self.ZIG_R
                    y = math.log(1 - self.uniform())
                    if -2 * y >= x * x:
                        return x - self.ZIG_R if u < 0 else self.ZIG_R - x
            x = u * x_tab[i]
            f0 = math.exp(-0.5 * (x_tab[i] ** 2 - x * x))
            f1 = math.exp(-0.5 * (x_tab[i + 1] ** 2 - x * x))
            if f1 + self.uniform() * (f0 - f1) < 1:
                return x


class BufferedStream:
    """A filter's normals as its buffer defines them: the unread buffered values, then the generator's."""

    def __init__(self, unread, state):
        self.queue = [float(z) for z in unread]
        self.gen = XorShift128(state)

    def normal(self):
        return self.queue.pop(0) if self.queue else self.gen.normal()


def systematic(w, u0, n):
    """Systematic resampling by the cumulative sum and a search per pointer."""
    cum = np.cumsum(w)
    out = []
    for j in range(n):
        pointer = (u0 + j) / n
        i = 0
        while i < len(w) - 1 and pointer > cum[i]:
            i += 1
        out.append(i)
    return np.array(out)


# ------------------------------------------------------------------ filters


def sideslip_step(x, log_w, gen, p, c, q, est):
    """Sideslip-particle-filter-4ws §3 steps 2–7 (already initialised, above min speed).

    ``x`` is a list of [v, r] per particle; ``gen.normal()`` gives the filter's stream. Each block of
    normals is drawn v for all particles first, then r.
    """
    from estimator_rt.filters import sideslip_pf as S

    n = len(x)
    u = q[S.Q_U]
    args = (u, q[S.Q_DELTA1], q[S.Q_DELTA2], q[S.Q_FX1], q[S.Q_FX2], q[S.Q_MU1], q[S.Q_MU2])
    fz = [q[S.Q_FZ_FL + k] for k in range(4)]
    fxw = [q[S.Q_FX_FL + k] for k in range(4)]
    muw = [q[S.Q_MU_FL + k] for k in range(4)]
    peaked = c[S.C_MODEL] > 0.5
    zv = [gen.normal() for _ in range(n)]
    zr = [gen.normal() for _ in range(n)]
    loglik = []
    for i in range(n):
        if peaked:
            vd, rd, _ = single_track_peaked_f32(x[i][0], x[i][1], *args, fz, p, q[S.Q_MZ], fxw, muw)
            v, r = x[i][0] + q[S.Q_DT] * vd, x[i][1] + q[S.Q_DT] * rd
        else:
            v, r = euler_step(x[i][0], x[i][1], *args, q[S.Q_DT], p, q[S.Q_K1], q[S.Q_K2])
        v += c[S.C_PROC_V] * zv[i]
        r += c[S.C_PROC_R] * zr[i]
        x[i] = [v, r]
        if peaked:
            ay = single_track_peaked_f32(v, r, *args, fz, p, 0.0, fxw, muw)[2]
        else:
            ay = single_track(v, r, *args, p, q[S.Q_K1], q[S.Q_K2])[2]
        e = np.array([q[S.Q_AY] - ay, q[S.Q_R] - r])
        W = np.diag([c[S.C_W_AY], c[S.C_W_R]])
        loglik.append(log_w[i] - e @ W @ e)
    m = max(loglik)
    w = np.exp(np.array(loglik) - m)
    w /= w.sum()
    xs = np.array(x)
    v_hat, r_hat = w @ xs[:, 0], w @ xs[:, 1]
    betas = np.arctan2(xs[:, 0], u)
    sigma = math.sqrt(w @ (betas - w @ betas) ** 2)
    if c[S.C_RESAMPLING] < 0.5:
        zv = [gen.normal() for _ in range(n)]
        zr = [gen.normal() for _ in range(n)]
        for i in range(n):
            x[i] = [v_hat + c[S.C_SPREAD_V] * zv[i], r_hat + c[S.C_SPREAD_R] * zr[i]]
            log_w[i] = 0.0
    else:
        for i in range(n):
            log_w[i] = loglik[i] - m
        if 1.0 / np.sum(w**2) < 0.5 * n:
            u0 = 0.5 * math.erfc(-gen.normal() / math.sqrt(2.0))  # Φ(z): a uniform from the stream
            idx = systematic(w, u0, n)
            x[:] = [list(xs[j]) for j in idx]
            log_w[:] = [0.0] * n
    return v_hat, r_hat, math.atan2(v_hat, u), sigma


def friction_excitation(z, kappa, fz, p, mu_min, mu_max, noise, slip_err):
    mu_req = min(max(abs(z) / (fz * max(1 + p[P.TM_DEGRESSION] * (fz - p[P.FZ_NOM]), 0.1)), mu_min), mu_max)
    k = max(abs(kappa) - slip_err, 0.0)
    return abs(tmsimple_fx(k, fz, mu_max, p) - tmsimple_fx(k, fz, mu_req, p)) / noise


def friction_fixed_posterior(grid, z, kappa, fz, p, noise):
    """Weighted mean of the fixed set under this step's Gaussian likelihood."""
    ll = np.array([-0.5 * ((z - tmsimple_fx(kappa, fz, m, p)) / noise) ** 2 for m in grid])
    w = np.exp(ll - ll.max())
    return float(w @ grid / w.sum())


# ------------------------------------------------------------------ literature baselines (issue 7)


def bicycle_steady_v_lab(u, delta, p):
    """Lab Task 1.a closed form.

    v = u (l_r l C12 C34 − l_f C12 m u²) δ / (l² C12 C34 + m u² (l_r C34 − l_f C12)).
    """
    lf, lr, m = p[P.A1], p[P.A2], p[P.MASS]
    c12, c34 = p[P.C_Y1], p[P.C_Y2]
    l = lf + lr
    num = u * (lr * l * c12 * c34 - lf * c12 * m * u * u) * delta
    return num / (l * l * c12 * c34 + m * u * u * (lr * c34 - lf * c12))


def bicycle_steady_v(u, d1, d2, p):
    """Steady state of the linear single-track model with front and rear steer, by np.linalg.solve."""
    c1, c2, a1, a2, m = p[P.C_Y1], p[P.C_Y2], p[P.A1], p[P.A2], p[P.MASS]
    # F1 = c1 (d1 − (v + a1 r)/u), F2 = c2 (d2 − (v − a2 r)/u); F1 + F2 = m u r; a1 F1 = a2 F2.
    M = np.array([[-(c1 + c2) / u, -(c1 * a1 - c2 * a2) / u - m * u],
                  [-(a1 * c1 - a2 * c2) / u, -(a1 * a1 * c1 + a2 * a2 * c2) / u]])
    b = np.array([-(c1 * d1 + c2 * d2), -(a1 * c1 * d1 - a2 * c2 * d2)])
    return float(np.linalg.solve(M, b)[0])


def washout_step(state, u, d1, d2, a_y, r, dt, ay_ok, r_ok, p, T_fixed, adaptive, t_min, t_max, j_full, tau):
    """Lab Task 1.c/1.f: v_wo' = v_kin' + (v_mod − v_wo)/T with an exact-exponential blend."""
    v_mod = bicycle_steady_v(u, d1, d2, p)
    if state is None:
        state = {"v": v_mod, "jerk": 0.0, "ay_prev": a_y}
    T = T_fixed
    if adaptive:
        state["jerk"] += (1 - math.exp(-dt / tau)) * ((a_y - state["ay_prev"]) / dt - state["jerk"])
        T = t_min + (t_max - t_min) * min(abs(state["jerk"]) / j_full, 1.0)
    state["ay_prev"] = a_y
    if ay_ok and r_ok:
        state["v"] += dt * (a_y - r * u)
    state["v"] += (1 - math.exp(-dt / T)) * (v_mod - state["v"])
    state["T"] = T
    return state


def kinematic_kf_step(x, P, a_x, a_y, r, dt, u_mean, Q, R_u, vint=None, R_v=None):
    """Thesis §6.2: x' = (I − Δt A)⁻¹ (x + Δt a), A = [[0, r], [−r, 0]]; joint update with H."""
    A = np.array([[0.0, r], [-r, 0.0]])
    F = np.linalg.inv(np.eye(2) - dt * A)
    x = F @ (x + dt * np.array([a_x, a_y]))
    P = F @ P @ F.T + Q * np.eye(2)
    rows, z, rv = [], [], []
    if np.isfinite(u_mean):
        rows.append([1.0, 0.0])
        z.append(u_mean)
        rv.append(R_u)
    if vint is not None:
        rows.append([0.0, 1.0])
        z.append(vint)
        rv.append(R_v)
    if rows:
        H = np.array(rows)
        S = H @ P @ H.T + np.diag(rv)
        K = P @ H.T @ np.linalg.inv(S)
        x = x + K @ (np.array(z) - H @ x)
        P = (np.eye(2) - K @ H) @ P
    return x, P


def two_track_derivatives(x, d1, d2, fx, fz, p, tyre, c_alpha, pac, drag):
    """Thesis eqs. (37)–(38), (43), (48) as printed, wheels 11 12 21 22 = FL FR RL RR (δ_i1 = δ_i2)."""
    u, v, r = x
    a1, a2, t1, t2 = p[P.A1], p[P.A2], p[P.TRACK_F], p[P.TRACK_R]
    alphas = [d1 - math.atan((v + r * a1) / (u - r * t1 / 2)),
              d1 - math.atan((v + r * a1) / (u + r * t1 / 2)),
              d2 - math.atan((v - r * a2) / (u - r * t2 / 2)),
              d2 - math.atan((v - r * a2) / (u + r * t2 / 2))]
    Y = []
    for a, z in zip(alphas, fz, strict=True):
        if tyre == "linear":
            Y.append(c_alpha * a)
        else:
            B, C, E, pa1, pa2 = pac
            D = (pa1 * z + pa2) * z
            Y.append(D * math.sin(C * math.atan(B * a - E * (B * a - math.atan(B * a)))))
    X = fx
    Y11, Y12, Y21, Y22 = Y
    X11, X12, X21, X22 = X
    m, J = p[P.MASS], p[P.J_Z]
    c1, s1, c2, s2 = math.cos(d1), math.sin(d1), math.cos(d2), math.sin(d2)
    fd = drag * u * abs(u)
    u_dot = (X11 * c1 + X12 * c1 + X21 * c2 + X22 * c2
             - Y11 * s1 - Y12 * s1 - Y21 * s2 - Y22 * s2 - fd) / m + v * r
    v_dot = (Y11 * c1 + Y12 * c1 + Y21 * c2 + Y22 * c2
             + X11 * s1 + X12 * s1 + X21 * s2 + X22 * s2) / m - u * r
    r_dot = ((Y11 * c1 + Y12 * c1 + X11 * s1 + X12 * s1) * a1
             - (Y21 * c2 + Y22 * c2 + X21 * s2 + X22 * s2) * a2
             + (X12 * c1 - X11 * c1) * t1 / 2 + (X22 * c2 - X21 * c2) * t2 / 2
             + (Y11 * s1 - Y12 * s1) * t1 / 2 + (Y21 * s2 - Y22 * s2) * t2 / 2) / J
    return np.array([u_dot, v_dot, r_dot])


def ekf_step(x, P, d1, d2, fx, fz, dt, u_mean, r_meas, p, tyre, c_alpha, pac, drag, Q, R, h_rel=1e-6):
    """Thesis §7.1: Euler prediction, forward-difference Jacobian, joint update of (u_mean, r)."""
    f0 = two_track_derivatives(x, d1, d2, fx, fz, p, tyre, c_alpha, pac, drag)
    A = np.eye(3)
    for j in range(3):
        h = h_rel * (1 + abs(x[j]))
        xp = x.copy()
        xp[j] += h
        A[:, j] += dt * (two_track_derivatives(xp, d1, d2, fx, fz, p, tyre, c_alpha, pac, drag) - f0) / h
    x = x + dt * f0
    P = A @ P @ A.T + np.diag(Q)
    H = np.array([[1.0, 0, 0], [0, 0, 1.0]])
    S = H @ P @ H.T + np.diag(R)
    K = P @ H.T @ np.linalg.inv(S)
    x = x + K @ (np.array([u_mean, r_meas]) - H @ x)
    P = (np.eye(3) - K @ H) @ P
    return x, 0.5 * (P + P.T)


def ukf_bicycle_f(x, d1, d2, p):
    """Lab Task 2.a step 4 (with the rear steer δ2), returns (ẋ, a_y)."""
    vx, vy, r = x
    lf, lr, m, Iz = p[P.A1], p[P.A2], p[P.MASS], p[P.J_Z]
    F12 = -p[P.C_Y1] * (math.atan((vy + r * lf) / vx) - d1)
    F34 = -p[P.C_Y2] * (math.atan((vy - r * lr) / vx) - d2)
    ay = (F34 * math.cos(d2) + F12 * math.cos(d1)) / m
    return np.array([-(F12 * math.sin(d1) + F34 * math.sin(d2)) / m + r * vy, ay - r * vx,
                     (lf * F12 * math.cos(d1) - lr * F34 * math.cos(d2)) / Iz]), ay


def ukf_step(x, P, d1, d2, dt, y, p, Q, R, alpha=1.0, beta=0.0, kappa=0.0):
    """Lab Task 2 (toolbox ukf_predict1 / ukf_update1), RK4 prediction, all measurements valid."""
    n = 3
    lam = alpha ** 2 * (n + kappa) - n
    wm = np.full(2 * n + 1, 0.5 / (n + lam))
    wc = wm.copy()
    wm[0] = lam / (n + lam)
    wc[0] = lam / (n + lam) + 1 - alpha ** 2 + beta

    def sigma(m, C):
        L = np.linalg.cholesky(C)
        s = math.sqrt(n + lam)
        return np.vstack([m, m + s * L.T, m - s * L.T])

    def rk4(z):
        k1 = ukf_bicycle_f(z, d1, d2, p)[0]
        k2 = ukf_bicycle_f(z + 0.5 * dt * k1, d1, d2, p)[0]
        k3 = ukf_bicycle_f(z + 0.5 * dt * k2, d1, d2, p)[0]
        k4 = ukf_bicycle_f(z + dt * k3, d1, d2, p)[0]
        return z + dt / 6 * (k1 + 2 * k2 + 2 * k3 + k4)

    X = np.array([rk4(s) for s in sigma(x, P)])
    m = wm @ X
    P = (X - m).T @ np.diag(wc) @ (X - m) + np.diag(Q)
    X = sigma(m, P)
    Y = np.array([[s[0], ukf_bicycle_f(s, d1, d2, p)[1], s[2]] for s in X])
    mu = wm @ Y
    S = (Y - mu).T @ np.diag(wc) @ (Y - mu) + np.diag(R)
    C = (X - m).T @ np.diag(wc) @ (Y - mu)
    K = C @ np.linalg.inv(S)
    return m + K @ (y - mu), P - K @ S @ K.T


def axle_lateral_force(axle, a_y, mz, fx, delta, p):
    """F_y,axle in the wheel plane (models/mu_floor.py): m a_y* split over the axles with the moment."""
    other = p[P.A2] if axle == 0 else p[P.A1]
    sign = -1.0 if axle == 0 else 1.0
    return ((p[P.MASS] * a_y * other + sign * mz) / p[P.WHEELBASE] - fx * math.sin(delta)) / math.cos(delta)


def axle_bound_sample(axle, fx, fz, fy, delta, p, k, sigma_f, sigma_ay, sigma_rdot):
    """b = max(|(F_x, F_y)| − k σ, 0) / F_z of one axle, σ along the force (filters/axle_bound.py)."""
    if not (fz > 0 and math.isfinite(fx)):
        return 0.0
    var_x = 2 * sigma_f**2
    if not math.isfinite(fy):
        return max(abs(fx) - k * math.sqrt(var_x), 0.0) / fz
    l = p[P.WHEELBASE]
    other = p[P.A2] if axle == 0 else p[P.A1]
    var_y = ((p[P.MASS] * other * sigma_ay / l) ** 2
             + sigma_f**2 * (p[P.TRACK_F] ** 2 + p[P.TRACK_R] ** 2) / 2 / l**2
             + (p[P.J_Z] * sigma_rdot / l) ** 2 + var_x * math.sin(delta) ** 2) / math.cos(delta) ** 2
    f = math.hypot(fx, fy)
    var = (fx**2 * var_x + fy**2 * var_y) / f**2 if f > 0 else var_x + var_y
    return max(f - k * math.sqrt(var), 0.0) / fz


def axle_lateral_step(ac, p, q, meas, mz, dt, ab):
    """filters.axle_bound._axle_lateral_step on copies; returns (F_y (2,), M_AY (4,), new ab)."""
    from estimator_rt.filters import axle_bound as A
    from estimator_rt.filters import friction_pf as F
    from estimator_rt.filters import sideslip_pf as S

    ab = np.array(ab, dtype=float)
    cutoff = ac[A.AC_RDOT_CUTOFF]
    r_ok = q[S.Q_R_OK] > 0.5
    if cutoff > 0 and r_ok:
        if ab[A.AB_R_SEEN] > 0.5 and dt > 0:
            rdot = (q[S.Q_R] - ab[A.AB_R_PREV]) / dt
            # every tyre at the prior's highest μ: laterally on both lever arms, longitudinally on
            # the wider half track
            arm = 2 * p[P.A1] * p[P.A2] / p[P.WHEELBASE] + max(p[P.TRACK_F], p[P.TRACK_R]) / 2
            if abs(rdot) > ac[A.AC_MU_MAX] * p[P.GRAVITY] * p[P.MASS] * arm / p[P.J_Z]:
                ab[[A.AB_RDOT, A.AB_R_AGE]] = 0.0
                ab[A.AB_R_IMPLAUSIBLE] += 1
            else:
                gain = 1 - math.exp(-2 * math.pi * cutoff * dt)
                ab[A.AB_RDOT] += gain * (rdot - ab[A.AB_RDOT])
                ab[A.AB_R_AGE] += dt
        ab[A.AB_R_PREV] = q[S.Q_R]
        ab[A.AB_R_SEEN] = 1.0
    elif cutoff > 0:
        ab[[A.AB_R_SEEN, A.AB_RDOT, A.AB_R_AGE]] = 0.0
    settled = cutoff <= 0 or (r_ok and ab[A.AB_R_AGE] >= ac[A.AC_SETTLE])
    lateral = q[S.Q_AY_OK] > 0.5 and math.isfinite(mz) and settled
    mz = mz - (p[P.J_Z] * ab[A.AB_RDOT] if cutoff > 0 else 0.0)
    fy = np.full(2, np.nan)
    m_ay = np.full(4, np.nan)
    for axle in (0, 1):
        wheels = (2 * axle, 2 * axle + 1)
        fx = sum(meas[k, F.M_FX_BOUND] for k in wheels)
        fz = sum(meas[k, F.M_FZ] for k in wheels)
        if lateral:
            fy[axle] = axle_lateral_force(axle, q[S.Q_AY], mz, fx, q[S.Q_DELTA1 + axle], p)
        if fz > 0:
            m_ay[list(wheels)] = p[P.GRAVITY] * fy[axle] / fz
    ab[A.AB_FY:A.AB_FY + 2] = fy
    return fy, m_ay, ab


def axle_bound_step(ac, fc, p, q, meas, fr_est, dt, ab):
    """filters.axle_bound._axle_bound_step on copies, after ``axle_lateral_step``; returns (bound, new ab)."""
    from estimator_rt.filters import axle_bound as A
    from estimator_rt.filters import friction_pf as F
    from estimator_rt.filters import sideslip_pf as S

    ab = np.array(ab, dtype=float)
    bound = np.zeros(2)
    distrusted = [fr_est[k, F.EF_DISTRUST] > 0 for k in range(4)]
    fault_now = any(fr_est[k, F.EF_DISTRUST] >= fc[F.F_IMPLAUSIBLE_HOLD] for k in range(4))
    for axle in (0, 1):
        wheels = (2 * axle, 2 * axle + 1)
        ok = all(meas[k, F.M_OK] > 0.5 and not distrusted[k] for k in wheels)
        fx = sum(meas[k, F.M_FX_BOUND] for k in wheels)
        fz = sum(meas[k, F.M_FZ] for k in wheels)
        fy = math.nan if any(distrusted) else ab[A.AB_FY + axle]
        b = axle_bound_sample(axle, fx, fz, fy, q[S.Q_DELTA1 + axle], p, ac[A.AC_K],
                              ac[A.AC_SIGMA_F], ac[A.AC_SIGMA_AY], ac[A.AC_SIGMA_RDOT]) if ok else 0.0
        held = 0.0 if fault_now else ab[A.AB_HELD + axle] * (1 - min(dt / ac[A.AC_DECAY], 1.0))
        if ok and held > 0:
            def slips(k, held=held):
                z, kappa, load, v = meas[k, F.M_FX], meas[k, F.M_SLIP], meas[k, F.M_FZ], meas[k, F.M_SPEED]
                err = max(fc[F.F_SLIP_ERR], fc[F.F_SPEED_ERR] / v) if v > 0 else fc[F.F_SLIP_ERR]
                if not z * kappa > 0:
                    return False
                return tmsimple_fx(max(abs(kappa) - err, 0.0), load, held, p) - abs(z) > \
                    fc[F.F_LB_SIGMA] * fc[F.F_NOISE]
            if all(fr_est[k, F.EF_OPEN] > 0.5 or slips(k) for k in wheels):
                held = 0.0
        ab[A.AB_HELD + axle] = max(b, held)
        bound[axle] = ab[A.AB_HELD + axle]
    return bound, ab
