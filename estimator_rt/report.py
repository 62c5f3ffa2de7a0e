"""Accuracy of estimates against simulator truth: metrics, Markdown tables, plots."""

from __future__ import annotations

import logging
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from .errors import LogError
from .outputs import Out

log = logging.getLogger(__name__)
#: ``load_aligned`` warns when estimates and truth share less than this share of the longer span.
OVERLAP_WARN_FRACTION = 0.9

WHEELS = ("fl", "fr", "rl", "rr")
#: Road friction at or above this is "high μ" (dry tarmac) in the per-surface figures.
HIGH_MU = 0.8
#: A claimed μ̂ further than this from the truth is "confidently wrong" (issue #9).
WRONG_BY = 0.2
#: A μ step is detected once a claimed μ̂ lies within this of the new μ (issue #9).
STEP_TOL = 0.1
#: A change of the true μ at a wheel by more than this between two ticks is a μ step.
STEP_MIN = 0.2


def rmse(err: np.ndarray) -> float:
    """Root mean square, eq. (7) of sideslip-particle-filter-4ws; NaN for no samples."""
    return float(np.sqrt(np.mean(np.square(err)))) if err.size else float("nan")


def mae(err: np.ndarray) -> float:
    return float(np.mean(np.abs(err))) if err.size else float("nan")


def max_abs(err: np.ndarray) -> float:
    return float(np.max(np.abs(err))) if err.size else float("nan")


@dataclass
class Aligned:
    """Estimates and the truth interpolated to the estimate times, over the common interval."""

    t_s: np.ndarray
    est: dict[str, np.ndarray]
    truth: dict[str, np.ndarray]


def align(estimates: dict[str, np.ndarray], truth: dict[str, np.ndarray]) -> Aligned:
    """Interpolate every truth column to the estimate ticks that lie inside the truth's span."""
    t_e, t_t = estimates["t_s"], truth["t_s"]
    inside = (t_e >= t_t[0]) & (t_e <= t_t[-1])
    if not inside.any():
        raise ValueError(
            f"estimates ({t_e[0]:.3f}–{t_e[-1]:.3f} s) and truth ({t_t[0]:.3f}–{t_t[-1]:.3f} s) "
            "do not overlap"
        )
    t = t_e[inside]
    est = {k: v[inside] for k, v in estimates.items()}
    tru = {k: np.interp(t, t_t, v) for k, v in truth.items()}
    return Aligned(t, est, tru)


#: What ``evaluate`` and its plot read of each file with no fallback; a CSV from before the
#: availability state and the lower bounds (``mu_state_*``, ``mu_lower_*``) still evaluates.
ESTIMATE_COLUMNS = ("t_s", "beta", "sigma_beta", "sideslip_valid", "input_valid") + tuple(
    f"{c}_{w}" for c in ("mu", "mu_conf") for w in WHEELS)
TRUTH_COLUMNS = ("t_s", "beta_rad") + tuple(f"mu_max_{w}" for w in WHEELS)


def load_aligned(estimates_path: str | Path, truth_path: str | Path) -> Aligned:
    """``align`` of two CSV files (``offline`` estimates, ``simulate`` truth).

    Raises
    ------
    LogError
        Naming the file, when it cannot be read, lacks a column the evaluation reads, or its
        t_s is not a time base (NaN, out of order).
    """
    from .offline import read_csv  # offline imports the numba estimator; the tables need none of it

    data = []
    for path, columns in ((estimates_path, ESTIMATE_COLUMNS), (truth_path, TRUTH_COLUMNS)):
        table = read_csv(path)
        missing = [c for c in columns if c not in table]
        if missing:
            raise LogError(f"{path}: missing column(s) {', '.join(missing)}")
        t = table["t_s"]
        if not t.size:
            raise LogError(f"{path}: no rows")
        if not (np.all(np.isfinite(t)) and np.all(np.diff(t) >= 0)):
            # np.interp over a truth time base out of order returns numbers, all of them wrong
            raise LogError(f"{path}: t_s is not finite and non-decreasing")
        data.append(table)
    a = align(*data)
    spans = [t["t_s"][-1] - t["t_s"][0] for t in data]
    common = a.t_s[-1] - a.t_s[0]
    if common < OVERLAP_WARN_FRACTION * max(spans):
        log.warning("%s (%.1f s) and %s (%.1f s) overlap over %.1f s only; the figures are of that part "
                    "(a truth of another drive?)", estimates_path, spans[0], truth_path, spans[1], common)
    return a


def sideslip_errors(a: Aligned) -> np.ndarray:
    """β̂ − β [rad] over the ticks where the estimator calls β̂ valid."""
    valid = a.est["sideslip_valid"] > 0.5
    return (a.est["beta"] - a.truth["beta_rad"])[valid]


def sideslip_metrics(a: Aligned) -> dict[str, float]:
    """β RMSE / MAE / MAX [deg] over the valid ticks, their share of all ticks, and
    ``beta_within_2sigma_fraction``: the share of the valid ticks whose error is within ±2 σ_β, the
    output's own spread (about 95 % if σ_β were the error's standard deviation), over the ticks
    where both are finite (NaN without any, or without ``sigma_beta``)."""
    err = np.degrees(sideslip_errors(a))
    n_total = a.t_s.size
    sigma = a.est.get("sigma_beta")
    within = float("nan")
    if sigma is not None:
        both = np.abs(err), 2.0 * np.degrees(sigma[a.est["sideslip_valid"] > 0.5])
        known = np.isfinite(both[0]) & np.isfinite(both[1])
        if known.any():
            within = float(np.mean(both[0][known] <= both[1][known]))
    return {
        "beta_rmse_deg": rmse(err),
        "beta_mae_deg": mae(err),
        "beta_max_deg": max_abs(err),
        "beta_valid_fraction": err.size / n_total if n_total else float("nan"),
        "beta_within_2sigma_fraction": within,
    }


def _fraction(hit: np.ndarray, among: np.ndarray) -> float:
    return float((hit & among).sum() / among.sum()) if among.any() else float("nan")


def friction_metrics(a: Aligned) -> dict[str, dict[str, float]]:
    """Per wheel: the friction paper's figures and the ones of issue #9 that cannot hide a problem.

    ``mae`` / ``max`` are over all ticks with truth, as the friction paper's Table 1 reports them.
    A tick is *claimed* when the output's availability state is 2 (estimated); ``mae_claimed``,
    ``max_claimed`` and ``wrong_fraction`` (|μ̂ − μ| > WRONG_BY) are over claimed ticks only,
    ``claimed_fraction`` (the availability) and ``bound_fraction`` (state 1, lower bound only)
    over all ticks with truth. ``bound_violation_fraction`` is the share of ticks whose published
    lower bound exceeds the true μ; ``mean_bound`` the mean lower bound. A CSV written before the
    availability state and the lower bound existed has no ``mu_state_*`` / ``mu_lower_*``: what
    needs them is NaN, since such a CSV says nothing about a claim.
    """
    out = {}
    for i, w in enumerate(WHEELS):
        mu = a.est[Out(Out.MU_FL + i).name.lower()]
        conf = a.est[Out(Out.MU_CONF_FL + i).name.lower()]
        truth = a.truth[f"mu_max_{w}"]
        defined = np.isfinite(truth) & np.isfinite(mu)
        err = (mu - truth)[defined]
        n = max(int(defined.sum()), 1)
        m = {
            "mae": mae(err),
            "max": max_abs(err),
        }
        state = a.est.get(Out(Out.MU_STATE_FL + i).name.lower())
        if state is None:
            m.update(dict.fromkeys(("mae_claimed", "max_claimed", "wrong_fraction", "n_claimed",
                                    "claimed_fraction", "claimed_fraction_high_mu",
                                    "claimed_fraction_low_mu", "bound_fraction"), float("nan")))
        else:
            claimed = defined & (state == 2)
            err_c = (mu - truth)[claimed]
            m.update({
                "mae_claimed": mae(err_c),
                "max_claimed": max_abs(err_c),
                "wrong_fraction": (float(np.mean(np.abs(err_c) > WRONG_BY)) if err_c.size
                                   else float("nan")),
                "n_claimed": int(claimed.sum()),
                "claimed_fraction": float(claimed.sum() / n),
                "claimed_fraction_high_mu": _fraction(claimed, defined & (truth >= HIGH_MU)),
                "claimed_fraction_low_mu": _fraction(claimed, defined & (truth < HIGH_MU)),
                "bound_fraction": float((defined & (state == 1)).sum() / n),
            })
        bound = a.est.get(Out(Out.MU_LOWER_FL + i).name.lower())
        if bound is None:
            m.update(bound_violation_fraction=float("nan"), mean_bound=float("nan"))
        else:
            m.update(bound_violation_fraction=float((defined & (bound > truth)).sum() / n),
                     mean_bound=float(np.mean(bound[defined])) if defined.any() else float("nan"))
        m["mean_confidence"] = float(np.mean(conf[defined])) if defined.any() else float("nan")
        out[w] = m
    return out


#: Axles of the combined-force lower bound: output column and the two wheels it bounds.
AXLES = (("front", "mu_lower_axle_front", ("fl", "fr")), ("rear", "mu_lower_axle_rear", ("rl", "rr")))


def axle_bound_metrics(a: Aligned) -> dict[str, dict[str, float]]:
    """Per axle: the mean of the published axle lower bound and the share of ticks with truth on
    which it exceeds the true max(μ_L, μ_R) of the axle, the only μ it claims to bound
    (``filters.axle_bound``); ``max_bound`` its largest value."""
    out = {}
    for axle, col, (wl, wr) in AXLES:
        bound = a.est[col]
        truth = np.maximum(a.truth[f"mu_max_{wl}"], a.truth[f"mu_max_{wr}"])
        defined = np.isfinite(truth) & np.isfinite(bound)
        n = max(int(defined.sum()), 1)
        out[axle] = {
            "mean_bound": float(np.mean(bound[defined])) if defined.any() else float("nan"),
            "max_bound": float(np.max(bound[defined])) if defined.any() else float("nan"),
            "violation_fraction": float((defined & (bound > truth)).sum() / n),
        }
    return out


def step_detections(a: Aligned) -> list[dict]:
    """Every μ step at every wheel and how long until the output showed it.

    A step is a change of the wheel's true μ by more than STEP_MIN between two ticks. Times are
    from the step's tick to the first tick from then on (until the next step) that meets the
    test, inf when none does:

    * ``claim_s``: state 2 (estimated) with |μ̂ − μ_new| ≤ STEP_TOL, the new μ claimed;
    * ``bound_s`` (steps up only, inf for steps down): a published lower bound (state ≥ 1) of at
      least the midpoint (μ_old + μ_new) / 2, i.e. the output rules out the old road and every
      μ nearer to it than to the new one. A lower bound can only ever show a step up;
    * ``delay_s``: the detection, the earlier of the two;
    * ``withdrawn_s``: the output first stops claiming a value further than STEP_TOL from the new
      μ (0 when it claimed none at the step).

    ``excited`` says whether the wheel was updated at all after the step (bit i of
    FRICTION_VALID): without excitation nothing can be detected.
    """
    found = []
    valid_bits = a.est["friction_valid"].astype(np.int64)
    for i, w in enumerate(WHEELS):
        mu = a.est[Out(Out.MU_FL + i).name.lower()]
        state = a.est[Out(Out.MU_STATE_FL + i).name.lower()]
        bound = a.est[Out(Out.MU_LOWER_FL + i).name.lower()]
        truth = a.truth[f"mu_max_{w}"]
        # A step between two truth samples is interpolated over one tick or two: one step.
        moves = np.flatnonzero(np.diff(truth) != 0.0) + 1
        starts = [int(m) for j, m in enumerate(moves) if j == 0 or m - moves[j - 1] > 2]
        lasts = [int(moves[j]) for j in range(moves.size)
                 if j == moves.size - 1 or moves[j + 1] - moves[j] > 2]
        jumps = [(k0, kl) for k0, kl in zip(starts, lasts, strict=True)
                 if abs(truth[kl] - truth[k0 - 1]) > STEP_MIN]
        ends = [k0 for k0, _ in jumps[1:]] + [truth.size]
        for (k0, kl), k1 in zip(jumps, ends, strict=True):
            old, new = truth[k0 - 1], truth[kl]

            def first(hit, k0=k0):
                idx = np.flatnonzero(hit)
                return float(a.t_s[k0 + idx[0]] - a.t_s[k0]) if idx.size else float("inf")

            claim = first((state[k0:k1] == 2) & (np.abs(mu[k0:k1] - new) <= STEP_TOL))
            bound_s = (first((state[k0:k1] >= 1) & (bound[k0:k1] >= 0.5 * (old + new)))
                       if new > old else float("inf"))
            withdrawn = first(~((state[k0:k1] == 2) & (np.abs(mu[k0:k1] - new) > STEP_TOL)))
            found.append({"wheel": w, "t_s": float(a.t_s[k0]), "mu_before": float(old),
                          "mu_after": float(new), "delay_s": min(claim, bound_s), "claim_s": claim,
                          "bound_s": bound_s, "withdrawn_s": withdrawn,
                          "excited": bool(np.any((valid_bits[k0:k1] >> i) & 1))})
    return found


def detection_percentiles(delays_s) -> tuple[float, float]:
    """p50 and p90 [s] of detection delays; an undetected step counts as inf (it can make p90 inf)."""
    d = np.asarray(list(delays_s), dtype=float)
    if not d.size:
        return float("nan"), float("nan")
    return (float(np.percentile(d, 50, method="inverted_cdf")),
            float(np.percentile(d, 90, method="inverted_cdf")))


def fmt(x: float, digits: int = 3) -> str:
    return "–" if not np.isfinite(x) else f"{x:.{digits}f}"


def percent(x: float, digits: int = 1) -> str:
    return "–" if not np.isfinite(x) else f"{100 * x:.{digits}f} %"


def markdown_table(header: list[str], rows: list[list[str]]) -> str:
    lines = ["| " + " | ".join(header) + " |", "|" + "|".join("---" for _ in header) + "|"]
    lines += ["| " + " | ".join(r) + " |" for r in rows]
    return "\n".join(lines)


def evaluation_table(a: Aligned) -> str:
    """The table ``estimator-rt evaluate`` prints."""
    s = sideslip_metrics(a)
    parts = [
        markdown_table(
            ["β RMSE [deg]", "β MAE [deg]", "β MAX [deg]", "β valid", "β within ±2σ_β"],
            [[fmt(s["beta_rmse_deg"]), fmt(s["beta_mae_deg"]), fmt(s["beta_max_deg"]),
              f"{100 * s['beta_valid_fraction']:.0f} %", percent(s["beta_within_2sigma_fraction"])]],
        )
    ]
    f = friction_metrics(a)
    rows = [
        [w.upper(), fmt(m["mae"]), fmt(m["max"]), fmt(m["mae_claimed"]), fmt(m["max_claimed"]),
         percent(m["claimed_fraction"], 0), percent(m["wrong_fraction"]),
         percent(m["bound_fraction"], 0), fmt(m["mean_bound"], 2), fmt(m["mean_confidence"], 2)]
        for w, m in f.items()
    ]
    parts.append(
        markdown_table(
            ["wheel", "μ MAE", "μ MAX", "μ MAE (claimed)", "μ MAX (claimed)", "claimed",
             f"claimed off > {WRONG_BY}", "lower bound only", "mean bound", "mean conf"],
            rows,
        )
    )
    return "\n\n".join(parts)


#: Colours and names of the availability states 0, 1, 2 in the plots.
STATE_COLOURS = ("#d9d9d9", "#f0a830", "#3a9d4a")
STATE_NAMES = ("0 not observable", "1 lower bound only", "2 estimated (μ̂ claimed)")
#: Height of the band drawn on the allowed side of a lower bound line, as a constraint is drawn.
BAND = 0.06


def _claim_layers(ax, t: np.ndarray, a: Aligned, w: str, colour: str) -> None:
    """One wheel's truth, μ̂ and lower bound as the output states them (README "Friction output").

    μ̂ is drawn thick only where the state is 2 (claimed), dotted where it is held but not claimed;
    the lower bound as a step line where the state is ≥ 1, with a band of height BAND on its
    allowed side (μ ≥ bound). A CSV without ``mu_state_*`` / ``mu_lower_*`` (written before the
    availability state existed) says nothing about a claim: μ̂ is drawn plainly, labelled so, and
    no bound (``Out.MU_LOWER_*`` means something only where the state is ≥ 1).
    """
    name = w.upper()
    mu = a.est[f"mu_{w}"]
    state = a.est.get(f"mu_state_{w}")
    lower = a.est.get(f"mu_lower_{w}")
    ax.plot(t, a.truth[f"mu_max_{w}"], color=colour, ls="--", lw=1.0, label=f"μ_max {name} truth")
    if state is None or lower is None:
        ax.plot(t, mu, color=colour, lw=1.0, label=f"μ̂ {name} (no state in CSV)")
        return
    claimed = state == 2
    ax.plot(t, np.where(claimed, np.nan, mu), color=colour, lw=0.9, ls=":",
            label=f"μ̂ {name} held, not claimed")
    ax.plot(t, np.where(claimed, mu, np.nan), color=colour, lw=2.2, label=f"μ̂ {name} claimed")
    published = state >= 1
    bound = np.where(published, lower, np.nan)
    ax.plot(t, bound, color=colour, lw=1.0, drawstyle="steps-post", label=f"lower bound {name}")
    ax.fill_between(t, bound, bound + BAND, where=published, step="post", color=colour, lw=0.0,
                    alpha=0.25, label=f"μ {name} ≥ bound (band)")


def _axle_bound_layer(ax, t: np.ndarray, a: Aligned, col: str, wheels: tuple[str, str]) -> None:
    """The axle's combined-force bound, which bounds max(μ_L, μ_R) and neither wheel alone
    (``filters.axle_bound``); 0 says nothing and is left out. Skipped for a CSV without it."""
    bound = a.est.get(col)
    if bound is None:
        return
    left, right = (w.upper() for w in wheels)
    ax.plot(t, np.where(bound > 0, bound, np.nan), color="k", lw=1.3, drawstyle="steps-post",
            label=f"max(μ_{left}, μ_{right}) ≥ axle bound")


def _state_strip(ax, t: np.ndarray, a: Aligned, wheels: tuple[str, str]) -> bool:
    """Availability state over time, one row per wheel; a NaN state counts as 0, as on the bus.
    False (and a note in the strip) for a CSV without it."""
    from matplotlib.colors import BoundaryNorm, ListedColormap

    states = [a.est.get(f"mu_state_{w}") for w in wheels]
    ax.set_yticks(range(len(wheels)))
    ax.set_yticklabels([w.upper() for w in wheels], fontsize=7)
    if any(s is None for s in states):
        ax.text(0.5, 0.5, "no availability state in this CSV", transform=ax.transAxes,
                ha="center", va="center", fontsize=8)
        ax.set_ylim(len(wheels) - 0.5, -0.5)
        return False
    grid = np.nan_to_num(np.array(states, dtype=float), nan=0.0)
    ax.imshow(grid, aspect="auto", interpolation="nearest", cmap=ListedColormap(STATE_COLOURS),
              norm=BoundaryNorm([-0.5, 0.5, 1.5, 2.5], len(STATE_COLOURS)),
              extent=(t[0], t[-1], len(wheels) - 0.5, -0.5))
    return True


def plot_evaluation(a: Aligned, path: str | Path, title: str = "") -> None:
    """β̂ vs truth (with ±2σ); per axle what the friction output claims against the truth; input
    validity.

    Each axle panel shows per wheel the truth, μ̂ thick where claimed (state 2), the lower bound
    where published (state ≥ 1) with a band on its allowed side, and the axle bound on
    max(μ_L, μ_R); the strip below it the state per wheel. The confidence is not drawn: state 2 is
    confidence ≥ ``claim_confidence`` (``filters.friction_pf``), so the strip already shows what
    the confidence decides, and the state is what a consumer gets. Columns an older CSV lacks
    (``mu_state_*``, ``mu_lower_*``, ``mu_lower_axle_*``) are
    left out.
    """
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    from matplotlib.patches import Patch

    from .slots import Slot

    fig = plt.figure(figsize=(11, 12))
    # A fixed right margin holds the μ legends, so every panel keeps the same time axis.
    outer = fig.add_gridspec(4, 1, height_ratios=[3, 2.8, 2.8, 2.2], left=0.11, right=0.79,
                             top=0.965, bottom=0.05, hspace=0.18)
    ax = fig.add_subplot(outer[0])
    axes = [ax]
    for k in (1, 2):
        # Each axle's state strip sits right under its μ panel, so the two read as one.
        inner = outer[k].subgridspec(2, 1, height_ratios=[2.4, 0.3], hspace=0.06)
        axes += [fig.add_subplot(inner[0], sharex=ax), fig.add_subplot(inner[1], sharex=ax)]
    axes.append(fig.add_subplot(outer[3], sharex=ax))
    for panel in axes[:-1]:
        panel.tick_params(labelbottom=False)
    t = a.t_s - a.t_s[0]
    ax = axes[0]
    beta = np.degrees(a.est["beta"])
    sig = np.degrees(a.est["sigma_beta"])
    valid = a.est["sideslip_valid"] > 0.5
    ax.plot(t, np.degrees(a.truth["beta_rad"]), "k", lw=1.2, label="truth")
    ax.plot(t, np.where(valid, beta, np.nan), "C0", lw=1.0, label="β̂ (valid)")
    ax.fill_between(t, beta - 2 * sig, beta + 2 * sig, where=valid, color="C0", alpha=0.2, label="±2σ_β")
    ax.set_ylabel("β [deg]")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    ax.set_title(title or "sideslip and friction estimates vs truth")

    for row, (axle, col, wheels) in zip((1, 3), AXLES, strict=True):
        ax = axes[row]
        for j, w in enumerate(wheels):
            _claim_layers(ax, t, a, w, ("C0", "C3")[j])
        _axle_bound_layer(ax, t, a, col, wheels)
        ax.set_ylim(0, 1.4)
        ax.set_ylabel(f"μ, {axle} axle")
        ax.legend(loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=7, frameon=False)
        ax.grid(alpha=0.3)
        has_state = _state_strip(axes[row + 1], t, a, wheels)
    if has_state:
        patches = [Patch(color=c, label=n) for c, n in zip(STATE_COLOURS, STATE_NAMES, strict=True)]
        axes[2].legend(handles=patches, loc="upper left", bbox_to_anchor=(1.005, 1.0), fontsize=7,
                       frameon=False, title="availability state", title_fontsize=7)

    ax = axes[5]
    bits = a.est["input_valid"].astype(np.int64)
    grid = np.array([(bits >> s.value) & 1 for s in Slot], dtype=float)
    ax.imshow(grid, aspect="auto", interpolation="nearest", cmap="RdYlGn", vmin=0, vmax=1,
              extent=(t[0], t[-1], len(Slot) - 0.5, -0.5))
    ax.set_yticks(range(len(Slot)))
    ax.set_yticklabels([s.name.lower() for s in Slot], fontsize=6)
    ax.set_xlabel("time [s]")
    ax.set_title("input validity (green: valid)", fontsize=9)
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path, dpi=110)
    plt.close(fig)
