"""atan, sin and exp without branches, so LLVM can vectorise the particle loops that call them.

numba here has no SVML, so ``math.atan`` / ``math.sin`` / ``math.exp`` in a loop are scalar libm
calls, ~5 ns each; the peaked sideslip step makes 16 of them per particle (issue #5). These are
the Cephes double-precision algorithms (S. L. Moshier, Cephes Math Library 2.8, ``atan.c``,
``sin.c``, ``exp.c``: the same range reductions and rational / polynomial coefficients), written
with selects instead of branches: every path is computed and one is kept, which costs a few
flops and lets a loop of them run 8 doubles to an AVX-512 register. Accuracy: within 2 ulp of
libm over the ranges tested in ``tests/test_vecmath.py`` (Cephes quotes ~1e-16 relative).

No ``fastmath``: the results are the same on every run of one machine, and the filter's twins in
``tests/naive.py`` (libm) agree to ~1e-15 relative.

``_atan_f32`` and ``_sin_f32`` are the single-precision Cephes algorithms (``atanf.c``, ``sinf.c``:
three-way reduction and a degree-9 odd polynomial for atan, Cody–Waite reduction by π/4 in three
float32 parts and degree-7 / degree-8 polynomials for sin), every operation in float32, for the
peaked tyre's shape factor in the sideslip filter: a float32 loop runs 8 lanes to an AVX2 register
instead of 4, and the float32 polynomials are shorter (issue #5). Their error, a few float32 ulp,
is stated in ``tests/test_vecmath.py``; ``tests/naive.py`` holds bit-identical plain-Python twins.
"""

import math

import numpy as np
from numba import njit

_T3P8 = 2.41421356237309504880  # tan(3π/8)
_MOREBITS = 6.123233995736765886130e-17  # π/2 − fl(π/2)
_P0, _P1, _P2, _P3, _P4 = (-8.750608600031904122785e-1, -1.615753718733365076637e1,
                           -7.500855792314704667340e1, -1.228866684490136173410e2,
                           -6.485021904942025371773e1)
_Q0, _Q1, _Q2, _Q3, _Q4 = (2.485846490142306297962e1, 1.650270098316988542046e2,
                           4.328810604912902668951e2, 4.853903996359136964868e2,
                           1.945506571482613964425e2)

_DP1 = 7.85398125648498535156e-1  # π/4 in three parts (Cody–Waite reduction)
_DP2 = 3.77489470793079817668e-8
_DP3 = 2.69515142907905952645e-15
_FOPI = 1.27323954473516268615  # 4/π
_S0, _S1, _S2, _S3, _S4, _S5 = (1.58962301576546568060e-10, -2.50507477628578072866e-8,
                                2.75573136213857245213e-6, -1.98412698295895385996e-4,
                                8.33333333332211858878e-3, -1.66666666666666307295e-1)
_K0, _K1, _K2, _K3, _K4, _K5 = (-1.13585365213876817300e-11, 2.08757008419747316778e-9,
                                -2.75573141792967388112e-7, 2.48015872888517045348e-5,
                                -1.38888888888730564116e-3, 4.16666666666665929218e-2)

_LOG2E = 1.4426950408889634073599
_C1 = 6.93145751953125e-1  # ln 2 in two parts
_C2 = 1.42860682030941723212e-6
_EP0, _EP1, _EP2 = 1.26177193074810590878e-4, 3.02994407707441961300e-2, 9.99999999999999999910e-1
_EQ0, _EQ1, _EQ2, _EQ3 = (3.00198505138664455042e-6, 2.52448340349684104192e-3,
                          2.27265548208155028766e-1, 2.00000000000000000009e0)
EXP_UNDERFLOW = -700.0  #: exp(x) for x below this is returned as 0 (e^−700 ≈ 1e−304)


@njit(cache=True, error_model="numpy", inline="always")
def _atan(x):
    """atan(x), Cephes ``atan``: reduce |x| to ≤ 0.66 by tan(3π/8) and π/4, then P(z)/Q(z)."""
    a = abs(x)
    big = a > _T3P8
    mid = a > 0.66
    # One division for the three reductions: −1/a, (a − 1)/(a + 1) or a/1.
    num = -1.0 if big else (a - 1.0 if mid else a)
    den = a if big else (a + 1.0 if mid else 1.0)
    t = num / den
    y0 = 0.5 * math.pi if big else (0.25 * math.pi if mid else 0.0)
    tail = _MOREBITS if big else (0.5 * _MOREBITS if mid else 0.0)
    z = t * t
    pz = (((_P0 * z + _P1) * z + _P2) * z + _P3) * z + _P4
    qz = ((((z + _Q0) * z + _Q1) * z + _Q2) * z + _Q3) * z + _Q4
    y = y0 + ((t * (z * pz / qz) + t) + tail)
    return -y if x < 0.0 else y


@njit(cache=True, error_model="numpy", inline="always")
def _sin(x):
    """sin(x), Cephes ``sin``: octant j of |x|, Cody–Waite reduction, sin or cos polynomial."""
    a = abs(x)
    y = np.floor(a * _FOPI)
    y = y + 1.0 if (y - 2.0 * np.floor(0.5 * y)) > 0.5 else y  # map odd octants to even
    j = y - 8.0 * np.floor(y * 0.125)  # octant 0, 2, 4, 6
    neg = (x < 0.0) != (j > 3.5)
    j = j - 4.0 if j > 3.5 else j
    z = ((a - y * _DP1) - y * _DP2) - y * _DP3
    zz = z * z
    s = z + z * zz * (((((_S0 * zz + _S1) * zz + _S2) * zz + _S3) * zz + _S4) * zz + _S5)
    c = 1.0 - 0.5 * zz + zz * zz * (((((_K0 * zz + _K1) * zz + _K2) * zz + _K3) * zz + _K4) * zz + _K5)
    r = c if j > 1.0 else s
    return -r if neg else r


@njit(cache=True, error_model="numpy", inline="always")
def _pow2(k):
    """2**k for an integral float k in [−1023, 0], exactly, by the bits of −k (no bit casts)."""
    m = -k
    f = 1.0
    # Eleven exact power-of-two factors 2^(−2^b), picked by the bits of m.
    f *= 2.0 ** -512 if m >= 512.0 else 1.0
    m = m - 512.0 if m >= 512.0 else m
    f *= 2.0 ** -256 if m >= 256.0 else 1.0
    m = m - 256.0 if m >= 256.0 else m
    f *= 2.0 ** -128 if m >= 128.0 else 1.0
    m = m - 128.0 if m >= 128.0 else m
    f *= 2.0 ** -64 if m >= 64.0 else 1.0
    m = m - 64.0 if m >= 64.0 else m
    f *= 2.0 ** -32 if m >= 32.0 else 1.0
    m = m - 32.0 if m >= 32.0 else m
    f *= 2.0 ** -16 if m >= 16.0 else 1.0
    m = m - 16.0 if m >= 16.0 else m
    f *= 2.0 ** -8 if m >= 8.0 else 1.0
    m = m - 8.0 if m >= 8.0 else m
    f *= 2.0 ** -4 if m >= 4.0 else 1.0
    m = m - 4.0 if m >= 4.0 else m
    f *= 0.25 if m >= 2.0 else 1.0
    m = m - 2.0 if m >= 2.0 else m
    f *= 0.5 if m >= 1.0 else 1.0
    return f


@njit(cache=True, error_model="numpy", inline="always")
def _exp_nonpositive(x):
    """exp(x) for x ≤ 0 (the particle weights' exp(log w − max)), Cephes ``exp``; 0 below −700.

    A NaN gives NaN (the filter's re-initialisation test sees it).
    """
    xc = EXP_UNDERFLOW if x < EXP_UNDERFLOW else x  # −inf too; a NaN stays
    kc = np.floor(_LOG2E * xc + 0.5)
    r = (xc - kc * _C1) - kc * _C2
    rr = r * r
    pr = r * ((_EP0 * rr + _EP1) * rr + _EP2)
    qr = ((_EQ0 * rr + _EQ1) * rr + _EQ2) * rr + _EQ3
    e = (1.0 + 2.0 * (pr / (qr - pr))) * _pow2(kc)
    return 0.0 if x < EXP_UNDERFLOW else e


_F32 = np.float32
_F_ZERO, _F_ONE, _F_HALF, _F_TWO, _F_FOUR, _F_EIGHT = (_F32(0.0), _F32(1.0), _F32(0.5), _F32(2.0), _F32(4.0),
                                                      _F32(8.0))
_F_T3P8 = _F32(2.414213562373095)  # tan(3π/8)
_F_TP8 = _F32(0.4142135623730950)  # tan(π/8)
_F_PIO2 = _F32(0.5 * math.pi)
_F_PIO4 = _F32(0.25 * math.pi)
_FA0, _FA1, _FA2, _FA3 = (_F32(8.05374449538e-2), _F32(-1.38776856032e-1), _F32(1.99777106478e-1),
                          _F32(-3.33329491539e-1))
_F_FOPI = _F32(1.27323954473516)  # 4/π
_F_DP1, _F_DP2, _F_DP3 = _F32(0.78515625), _F32(2.4187564849853515625e-4), _F32(3.77489497744594108e-8)
_FS0, _FS1, _FS2 = _F32(-1.9515295891e-4), _F32(8.3321608736e-3), _F32(-1.6666654611e-1)
_FK0, _FK1, _FK2 = _F32(2.443315711809948e-5), _F32(-1.388731625493765e-3), _F32(4.166664568298827e-2)
_F_3P5, _F_EIGHTH = _F32(3.5), _F32(0.125)


@njit(cache=True, error_model="numpy", inline="always")
def _atan_f32(x):
    """atan(x) of a float32, in float32: Cephes ``atanf``, reduce |x| to ≤ tan(π/8), then x·P(x²)."""
    a = abs(x)
    big = a > _F_T3P8
    mid = a > _F_TP8
    # One division for the three reductions: −1/a, (a − 1)/(a + 1) or a/1.
    num = -_F_ONE if big else (a - _F_ONE if mid else a)
    den = a if big else (a + _F_ONE if mid else _F_ONE)
    t = num / den
    y0 = _F_PIO2 if big else (_F_PIO4 if mid else _F_ZERO)
    z = t * t
    y = y0 + ((((_FA0 * z + _FA1) * z + _FA2) * z + _FA3) * z * t + t)
    return -y if x < _F_ZERO else y


@njit(cache=True, error_model="numpy", inline="always")
def _sin_f32(x):
    """sin(x) of a float32, in float32: Cephes ``sinf``, octant of |x|, sin or cos polynomial."""
    a = abs(x)
    y = np.floor(a * _F_FOPI)
    y = y + _F_ONE if (y - _F_TWO * np.floor(_F_HALF * y)) > _F_HALF else y  # odd octants to even
    j = y - _F_EIGHT * np.floor(y * _F_EIGHTH)  # octant 0, 2, 4, 6
    neg = (x < _F_ZERO) != (j > _F_3P5)
    j = j - _F_FOUR if j > _F_3P5 else j
    z = ((a - y * _F_DP1) - y * _F_DP2) - y * _F_DP3
    zz = z * z
    s = ((_FS0 * zz + _FS1) * zz + _FS2) * zz * z + z
    c = ((_FK0 * zz + _FK1) * zz + _FK2) * zz * zz - _F_HALF * zz + _F_ONE
    r = c if j > _F_ONE else s
    return -r if neg else r


def atan(x: float) -> float:
    """atan(x) [rad], branch-free Cephes form (module docstring)."""
    return _atan(float(x))


def atan_f32(x) -> np.float32:
    """atan(x) [rad] in float32, branch-free Cephes ``atanf`` (module docstring)."""
    return _atan_f32(np.float32(x))
