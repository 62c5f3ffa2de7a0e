"""β RMSE / MAX of manoeuvres over simulator seeds, default config (or ``--config``).

    PYTHONPATH=. python tools/beta_seeds.py --out out/beta_seeds --seeds 0,1,2,3 braking_mu_split

Simulates each manoeuvre once per seed (noise on) into ``OUT/seed_N`` and replays it through the
estimator as the accuracy bench does (``accuracy.run_case``); prints one Markdown table, seeds as
columns. A change that one seed favours and the others do not is noise, not a gain (README,
"Yaw moment and per-wheel μ on a μ-split").
"""

from __future__ import annotations

import argparse
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))

from estimator_rt.accuracy import run_case, simulate_suite  # noqa: E402
from estimator_rt.config import load_config  # noqa: E402
from estimator_rt.report import markdown_table, sideslip_metrics  # noqa: E402

ROOT = Path(__file__).resolve().parent.parent


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("manoeuvres", nargs="+")
    ap.add_argument("--out", type=Path, required=True)
    ap.add_argument("--seeds", default="0,1,2,3", help="comma-separated simulator seeds")
    ap.add_argument("--config", type=Path, default=ROOT / "config" / "default.yaml")
    args = ap.parse_args(argv)
    cfg = load_config(args.config)
    seeds = [int(s) for s in args.seeds.split(",")]
    rmse = {m: [] for m in args.manoeuvres}
    peak = {m: [] for m in args.manoeuvres}
    for seed in seeds:
        cases = simulate_suite(args.manoeuvres, cfg, args.out / f"seed_{seed}", seed)
        for name in args.manoeuvres:
            log, truth, _ = cases[name]
            m = sideslip_metrics(run_case(log, truth, cfg)[0])
            rmse[name].append(m["beta_rmse_deg"])
            peak[name].append(m["beta_max_deg"])
            print(f"  seed {seed} {name}: β RMSE {m['beta_rmse_deg']:.3f}°, MAX {m['beta_max_deg']:.3f}°",
                  flush=True)
    header = ["manoeuvre", "figure", *[f"seed {s}" for s in seeds], "mean"]
    rows = []
    for name in args.manoeuvres:
        for label, vals in (("β RMSE [deg]", rmse[name]), ("β MAX [deg]", peak[name])):
            rows.append([name, label, *[f"{v:.3f}" for v in vals], f"{sum(vals) / len(vals):.3f}"])
    print(markdown_table(header, rows))
    return 0


if __name__ == "__main__":
    sys.exit(main())
