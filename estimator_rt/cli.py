"""Command line: ``estimator-rt run | replay | offline | simulate | evaluate | bench | check-config | demo``.

Exit codes: 0 ok, 2 bad config or arguments, 1 runtime failure. Errors are one line on stderr.
"""

from __future__ import annotations

import argparse
import json
import logging
import os
import sys
import time
from pathlib import Path

from .config import Config, load_config
from .errors import CodecError, ConfigError, EstimatorError

REPO_ROOT = Path(__file__).resolve().parent.parent
DEFAULT_CONFIG = REPO_ROOT / "config" / "default.yaml"

log = logging.getLogger("estimator_rt")


def _config(path: str | None) -> Config:
    if path is None:
        path = os.environ.get("ESTIMATOR_RT_CONFIG")
        if path is None and DEFAULT_CONFIG.is_file():
            path = str(DEFAULT_CONFIG)
        if path is None:
            raise ConfigError("(none)", "", "no config given: pass --config FILE or set ESTIMATOR_RT_CONFIG")
    return load_config(path)


def cmd_check_config(args) -> int:
    from .io.bus import frames_needing_fd
    from .io.codec import load_codec
    from .io.mapping import mapping_table

    cfg = _config(args.config)
    decoder, encoder = load_codec(cfg)
    long = frames_needing_fd(cfg, decoder.dbcs, encoder.frames)
    if long and not cfg.bus.fd:
        raise ConfigError(str(cfg.source), "bus.fd", f"{', '.join(long)} longer than 8 bytes: needs fd: true")
    print(mapping_table(cfg, decoder.dbcs))
    print(f"{cfg.source}: ok — vehicle {cfg.vehicle.name}, {len(cfg.dbc)} DBC file(s), "
          f"{int(decoder.mapped.sum())} input slots mapped from {len(decoder.frame_ids)} frame IDs, "
          f"{cfg.sideslip.particles} sideslip particles, friction strategy {cfg.friction.strategy}, "
          f"bus {cfg.bus.interface}:{cfg.bus.channel}{' (CAN FD)' if cfg.bus.fd else ''}")
    return 0


def cmd_run(args) -> int:
    from . import service

    if not args.verbose:
        logging.getLogger("estimator_rt").setLevel(logging.INFO)
    return service.run(_config(args.config), interface=args.interface, channel=args.channel)


def cmd_offline(args) -> int:
    from .offline import replay_file, write_csv

    cfg = _config(args.config)
    t0 = time.perf_counter()
    result = replay_file(args.log, cfg)
    wall = time.perf_counter() - t0
    write_csv(result, args.out)
    stamps = result.stamps
    span = result.t_s[-1] - result.t_s[0] - stamps.gap_skipped_s  # the log time ticked through
    print(f"{args.out}: {result.t_s.size} ticks over {span:.1f} s of log, {result.frames} frames "
          f"({result.frames_rejected} not used"
          + (f", {stamps.bad} of them for their timestamps" if stamps.bad else "") + ")"
          + (f", {stamps.gaps} gap(s) in log time, {stamps.gap_skipped_s:.1f} s of it not ticked"
             if stamps.gaps else "")
          + (f", log clock stepped back {stamps.steps_back} time(s)" if stamps.steps_back else "")
          + f", {wall:.2f} s wall ({span / max(wall, 1e-9):.0f}× real time)")
    return 0


def cmd_replay(args) -> int:
    import signal

    from .replay import open_bus, play

    try:
        bus = open_bus(args.interface, args.channel)
    except ValueError as exc:
        print(f"estimator-rt: {exc}", file=sys.stderr)
        return 2
    stop = []
    # A signal ends the replay between frames, so the bus is shut down and the summary printed.
    signals = (signal.SIGINT, signal.SIGTERM)
    previous = {sig: signal.signal(sig, lambda *_: stop.append(True)) for sig in signals}
    try:
        stats = play(args.log, bus, speed=args.speed, loop=args.loop, duration_s=args.duration,
                     status_stream=None if args.quiet else sys.stderr, should_stop=lambda: bool(stop))
    finally:
        bus.shutdown()
        for sig, handler in previous.items():
            signal.signal(sig, handler)
    print(f"{args.log}: {stats.frames_sent} frames sent to {args.interface}:{args.channel} in "
          f"{stats.passes} pass(es), {stats.wall_s:.1f} s wall"
          + (f", {stats.send_errors} refused" if stats.send_errors else "")
          + (f", {stats.frames_skipped} error frames not sent" if stats.frames_skipped else "")
          + (", stopped by signal" if stats.stopped else ""))
    return 0


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = float("nan")
    if not value > 0 or value == float("inf"):
        raise argparse.ArgumentTypeError(f"expected a positive number, got {text!r}")
    return value


def _int_from(lo: int):
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            value = None
        if value is None or value < lo:
            raise argparse.ArgumentTypeError(f"expected an integer ≥ {lo}, got {text!r}")
        return value
    return parse


def _unknown_manoeuvre(names) -> bool:
    """Says so on stderr when one of ``names`` is not a simulated manoeuvre (before any work)."""
    from .sim import MANOEUVRES

    bad = [n for n in names if n not in MANOEUVRES]
    if bad:
        print(f"estimator-rt: unknown manoeuvre {bad[0]!r}; choose from: {', '.join(MANOEUVRES)}",
              file=sys.stderr)
    return bool(bad)


def cmd_simulate(args) -> int:
    from .sim import simulate

    if _unknown_manoeuvre([args.manoeuvre]):
        return 2
    cfg = _config(args.config)
    t0 = time.perf_counter()
    sim = simulate(args.manoeuvre, cfg.vehicle, Path(args.out), seed=args.seed, noise=not args.no_noise)
    print(f"{sim.log_path}, {sim.truth_path}: {args.manoeuvre} simulated in {time.perf_counter() - t0:.1f} s")
    if args.no_noise:
        print("perfect sensors repeat their values: replay with friction.stuck_sensor_check: false")
    return 0


def _can_plot() -> bool:
    """Whether matplotlib imports; if not, say how to install it."""
    try:
        import matplotlib  # noqa: F401
    except ImportError:
        print("estimator-rt: plotting needs matplotlib: pip install 'estimator-rt[plot]'", file=sys.stderr)
        return False
    return True


def cmd_evaluate(args) -> int:
    from .report import evaluation_table, load_aligned, plot_evaluation

    a = load_aligned(args.estimates, args.truth)
    print(evaluation_table(a))
    if args.plot:
        # matplotlib adds .png to a name without a suffix itself; say the file it writes.
        png = Path(args.plot) if Path(args.plot).suffix else Path(f"{args.plot}.png")
        if not _can_plot():
            return 1
        plot_evaluation(a, png, title=Path(args.estimates).stem)
        print(f"plot: {png}")
    return 0


def cmd_demo(args) -> int:
    from .offline import read_csv, replay_file, write_csv
    from .report import align, evaluation_table, plot_evaluation
    from .sim import simulate

    if _unknown_manoeuvre(args.manoeuvres):
        return 2
    if not _can_plot():  # before any work: every manoeuvre ends in a PNG
        return 1
    cfg = _config(args.config)
    out = Path(args.out)
    for name in args.manoeuvres:
        t0 = time.perf_counter()
        sim = simulate(name, cfg.vehicle, out, seed=args.seed, noise=True)
        t1 = time.perf_counter()
        result = replay_file(sim.log_path, cfg)
        t2 = time.perf_counter()
        est_path = out / f"{name}_estimates.csv"
        write_csv(result, est_path)
        a = align(read_csv(est_path), read_csv(sim.truth_path))
        png = out / f"{name}.png"
        plot_evaluation(a, png, title=f"{name}: {cfg.sideslip.particles} sideslip particles, "
                                      f"friction {cfg.friction.strategy}")
        span = result.t_s[-1] - result.t_s[0]
        print(f"\n## {name}: simulated in {t1 - t0:.1f} s, {span:.1f} s of log replayed in {t2 - t1:.2f} s "
              f"({span / (t2 - t1):.0f}× real time)\n")
        print(evaluation_table(a))
        print(f"\nfiles: {sim.log_path}, {sim.truth_path}, {est_path}, {png}")
    return 0


def cmd_bench(args) -> int:
    cfg = _config(args.config)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    if args.all_estimators:
        from .comparison import bench_all_estimators

        return bench_all_estimators(cfg, out, args.seed, args.steps, _machine())
    report: dict = {"date": time.strftime("%Y-%m-%d"), "machine": _machine()}
    text = [f"Measured {report['date']} on {report['machine']}."]
    if args.what in ("perf", "all"):
        from .bench import perf_markdown, run_perf

        perf = run_perf(cfg, out / "logs", n_steps=args.steps,
                        progress=lambda s: print(f"bench: {s}", file=sys.stderr))
        report["perf"] = perf
        text.append(perf_markdown(perf))
    if args.what == "filters":
        from .comparison import bench_sideslip_steps
        from .filters.bench import bench_filters

        rows = bench_filters(cfg, n_steps=args.steps)
        rows += [r for r in bench_sideslip_steps(cfg, args.steps) if r["particles"] == 0]
        report["filters"] = rows
        text.append(_rows_table(rows))
    if args.what == "decode":
        from .io.codec_bench import bench_decode

        d = bench_decode(cfg, args.steps)
        report["decode"] = d
        text.append("decode per frame: " + ", ".join(f"{k} {v}" if isinstance(v, int) else f"{k} {v:.4g}"
                                                     for k, v in d.items()))
    if args.what == "limit":
        from .limit_study import run_limit_study

        md_limit, report["limit"] = run_limit_study(cfg, out / "logs", args.seed, args.steps,
                                                    progress=lambda s: print(s, file=sys.stderr))
        text.append(md_limit)
    if args.what == "reliability":
        from .reliability import reliability_report

        md_rel, report["reliability"] = reliability_report(
            cfg, out / "reliability", progress=lambda s: print(f"bench: {s}", file=sys.stderr))
        text.append(md_rel)
    if args.what in ("accuracy", "all"):
        from .accuracy import (
            FRICTION_MANOEUVRES,
            SIDESLIP_MANOEUVRES,
            friction_table,
            sideslip_table,
            simulate_suite,
        )

        cases = simulate_suite(SIDESLIP_MANOEUVRES + FRICTION_MANOEUVRES, cfg, out / "logs", args.seed)
        print("sideslip accuracy:", file=sys.stderr)
        t_side, r_side = sideslip_table(cfg, cases, progress=lambda s: print(s, file=sys.stderr))
        print("friction accuracy:", file=sys.stderr)
        t_fric, r_fric = friction_table(cfg, cases, progress=lambda s: print(s, file=sys.stderr))
        report["sideslip_accuracy"], report["friction_accuracy"] = r_side, r_fric
        text += ["### Sideslip (cf. sideslip-particle-filter-4ws Table 1)", t_side,
                 "### Friction (cf. friction-particle-filter Table 1)", t_fric]
        from .tyre_sensitivity import sensitivity_report

        print("tyre sensitivity:", file=sys.stderr)
        t_sens, report["tyre_sensitivity"] = sensitivity_report(
            cfg, r_fric, out / "logs" / "tyre_sensitivity", args.seed,
            progress=lambda s: print(s, file=sys.stderr))
        text.append(t_sens)
    md = "\n\n".join(text) + "\n"
    (out / f"bench_{args.what}.md").write_text(md, encoding="utf-8")
    (out / f"bench_{args.what}.json").write_text(json.dumps(report, indent=2, default=float),
                                                 encoding="utf-8")
    print(md)
    print(f"written: {out / f'bench_{args.what}.md'}, {out / f'bench_{args.what}.json'}")
    return 0


def _rows_table(rows: list[dict]) -> str:
    from .report import markdown_table

    keys = list(rows[0])
    return markdown_table(keys, [[f"{r[k]:.3g}" if isinstance(r[k], float) else str(r[k]) for k in keys]
                                 for r in rows])


def _machine() -> str:
    import platform

    cpu = platform.processor() or platform.machine()
    try:
        for line in Path("/proc/cpuinfo").read_text().splitlines():
            if line.startswith("model name"):
                cpu = line.split(":", 1)[1].strip()
                break
    except OSError:
        pass
    return f"{cpu}, {os.cpu_count()} cores, Python {platform.python_version()}"


CONFIG_HELP = "config file (default: $ESTIMATOR_RT_CONFIG, else config/default.yaml)"


def build_parser() -> argparse.ArgumentParser:
    from .manoeuvre_names import MANOEUVRE_NAMES as MANOEUVRES

    p = argparse.ArgumentParser(prog="estimator-rt", description=__doc__.splitlines()[0])
    p.add_argument("-v", "--verbose", action="store_true", help="log at DEBUG")
    sub = p.add_subparsers(dest="command", required=True)

    s = sub.add_parser("run", help="the real-time service: fixed-period loop on a live CAN bus")
    s.add_argument("--config", help=CONFIG_HELP)
    s.add_argument("--interface", help="python-can interface, overrides bus.interface (socketcan, virtual)")
    s.add_argument("--channel", help="overrides bus.channel (can0, vcan0)")
    s.set_defaults(func=cmd_run)

    s = sub.add_parser("check-config", help="validate a config, its DBCs and signal map; print the mapping")
    s.add_argument("config", nargs="?")
    s.set_defaults(func=cmd_check_config)

    s = sub.add_parser("offline", help="replay a candump .log / .asc / .blf through the estimator")
    s.add_argument("log")
    s.add_argument("--config", help=CONFIG_HELP)
    s.add_argument("--out", required=True, help="estimates CSV to write")
    s.set_defaults(func=cmd_offline)

    s = sub.add_parser("replay", help="play a .log / .asc / .blf onto a CAN bus at its recorded pace")
    s.add_argument("log")
    s.add_argument("--channel", required=True, help="e.g. vcan0, can0")
    s.add_argument("--interface", default="socketcan", help="python-can interface: socketcan, virtual, ...")
    s.add_argument("--speed", type=_positive_float, default=1.0, help="playback rate (2 = twice as fast)")
    s.add_argument("--loop", action="store_true", help="start over at the end of the log")
    s.add_argument("--duration", type=_positive_float, help="stop after this many seconds of playback")
    s.add_argument("--quiet", action="store_true", help="no progress line")
    s.set_defaults(func=cmd_replay)

    s = sub.add_parser("simulate", help="simulate a manoeuvre: CAN log + truth CSV")
    s.add_argument("manoeuvre", help=f"one of: {', '.join(MANOEUVRES)}")
    s.add_argument("--out", required=True, help="directory for <manoeuvre>.log and <manoeuvre>_truth.csv")
    s.add_argument("--config", help="config whose vehicle to simulate")
    s.add_argument("--seed", type=_int_from(0), default=0)
    s.add_argument("--no-noise", action="store_true", help="perfect sensors")
    s.set_defaults(func=cmd_simulate)

    s = sub.add_parser("evaluate", help="accuracy of estimates against a truth file; optional PNG")
    s.add_argument("--estimates", required=True)
    s.add_argument("--truth", required=True)
    s.add_argument("--plot", help="PNG to write")
    s.set_defaults(func=cmd_evaluate)

    s = sub.add_parser("bench", help="benchmarks: stages, whole cycle, peers, replay speed; accuracy suite")
    s.add_argument("what", nargs="?", default="perf",
                   choices=("perf", "filters", "decode", "accuracy", "limit", "reliability", "all"),
                   help="perf (default): the performance table of issue #5; all: perf and accuracy; "
                        "limit: sideslip near the handling limit (issue #8); reliability: fuzzing, "
                        "dropouts, flood, faults (issue #6)")
    s.add_argument("--config", help=CONFIG_HELP)
    s.add_argument("--out", default="out/bench",
                   help="directory for bench_*.md / .json and the simulated drives, logs/ "
                        "(default: %(default)s)")
    s.add_argument("--steps", type=_int_from(1), default=20000, help="iterations per timing")
    s.add_argument("--seed", type=_int_from(0), default=0)
    s.add_argument("--all-estimators", action="store_true",
                   help="with accuracy only: every sideslip estimator (issue 7) in one table instead of the "
                        "accuracy tables, a PNG per manoeuvre")
    s.set_defaults(func=cmd_bench)

    s = sub.add_parser("demo", help="simulate drives, replay them offline, print accuracy, write PNGs")
    s.add_argument("--out", default="out/demo", help="directory for the logs, estimates and PNGs "
                   "(default: %(default)s)")
    s.add_argument("--config", help=CONFIG_HELP)
    s.add_argument("--seed", type=_int_from(0), default=0, help="simulator noise seed (default: 0)")
    s.add_argument("--manoeuvres", nargs="+", default=["sine_steer", "braking_mu_step_strong"],
                   help=f"of: {', '.join(MANOEUVRES)} (default: %(default)s)")
    s.set_defaults(func=cmd_demo)
    return p


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    logging.basicConfig(level=logging.DEBUG if args.verbose else logging.WARNING,
                        format="%(levelname)s %(name)s: %(message)s")
    out = getattr(args, "out", None)
    if args.func in (cmd_simulate, cmd_bench, cmd_demo) and out is not None and Path(out).exists() \
            and not Path(out).is_dir():
        print(f"estimator-rt: --out {out}: exists and is not a directory", file=sys.stderr)
        return 2
    if args.func is cmd_bench and args.all_estimators and args.what != "accuracy":
        print("estimator-rt: --all-estimators goes with `bench accuracy` only (it replaces its tables "
              "with every sideslip estimator's)", file=sys.stderr)
        return 2
    try:
        return args.func(args)
    except (ConfigError, CodecError) as exc:
        print(f"estimator-rt: {exc}", file=sys.stderr)
        return 2
    except (EstimatorError, ValueError, OSError) as exc:
        print(f"estimator-rt: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        return 130


if __name__ == "__main__":
    sys.exit(main())
