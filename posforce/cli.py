"""The ``posforce`` command: verify the model, simulate the paper, inspect recordings.

    posforce verify   [--json]
    posforce simulate [--case nonadaptive|adaptive|both] [--scenario FILE] [--json]
                      [--out DIR] [--force] [--spawn] [--connect [URL]] [--no-record]
                      [--no-figures] [--loop exact|sensor] [--engine compiled|python]
    posforce theorems [--scenario FILE] [--out DIR] [--json] [--engine compiled|python]
    posforce inspect  FILE.rrd [--json]
    posforce snapshot FILE.rrd --time T -o FILE.png
    posforce sweep    FILE|STUDY [--out DIR] [--scheduler ADDRESS] [--workers N]
                      [--resume] [--record] [--no-figures]
    posforce sweep-report DIR
    posforce cache    [--prune | --clear]

Bad input gets one line on stderr and exit status 2; a run stopped by Ctrl-C
exits 130 and one that fails midway exits 1, both keeping what they recorded.
Errors are :class:`posforce.errors.PosforceError`s, mapped to exit codes here;
anything else is a programming error and surfaces as a traceback.  Set
POSFORCE_DEBUG=1 for the traceback of a PosforceError too.
"""

from __future__ import annotations

import gc
import json
import os
import sys
from pathlib import Path

from .errors import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED, PosforceError, UsageError
from .interrupts import guard_extension_imports, is_interrupt

# before any extension module is imported: a Ctrl-C while one initializes is taken
# after it, as a KeyboardInterrupt (see guard_extension_imports)
guard_extension_imports()


# ------------------------------------------------------------------ verify
def cmd_verify(args) -> int:
    from .verification import identities, paper_check

    results = identities.run_all()
    rows = paper_check.run_paper_check()
    if args.json:
        print(json.dumps([r.as_dict() for r in rows], indent=1))
    else:
        print("Identities of the derived model")
        print(identities.format_results(results))
        print()
        print("The paper's printed equations against the derivation")
        print(paper_check.format_table(rows))
        print()
        print(paper_check.summary(rows))
    ok = identities.all_hold(results)
    if not ok:
        failed = [r.name for r in results if not r.holds]
        print(f"posforce verify: identities that do not hold: {', '.join(failed)}",
              file=sys.stderr)
    return 0 if ok else EXIT_FAILED


# ------------------------------------------------------------------ simulate
def _load_scenario(path: str | None):
    """The scenario file given, or the packaged paper scenario (ScenarioError: exit 2)."""
    from .simulation.scenario import load_scenario

    return load_scenario(path)


def _make_out(out: Path) -> None:
    _check_out(out)
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # e.g. a parent that cannot be written: bad input
        raise UsageError(f"--out {out}: cannot create the directory "
                         f"({exc.strerror or type(exc).__name__})") from None


def _check_out(out: Path) -> None:
    """An existing ``--out`` must be a directory this process can write (UsageError,
    exit 2, before anything is computed); a missing one is made later."""
    if not out.exists():
        return
    if not out.is_dir():
        raise UsageError(f"--out {out}: is a file, not a directory")
    import tempfile

    try:  # a real write, not the permission bits (root, read-only mounts, ACLs)
        with tempfile.TemporaryFile(dir=out):
            pass
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot write there "
                         f"({exc.strerror or type(exc).__name__})") from None


def _drop_if_empty(out: Path, created: bool) -> None:
    """Remove the output directory this command created if a failed run left it empty."""
    if created:  # not empty (or gone): left alone; the claims' lock and our claims go
        from .recording.paths import remove_if_empty

        remove_if_empty(out)


def _preflight(scenario, cases, label: str) -> None:
    """Check everything that can fail before a recording opens (ScenarioError: exit 2).

    The file's values were checked when it was read (keys, values, the constraint,
    the unknowns' regressor, the limits on horizon, samples and memory); here the
    scenario as the command changed it is checked again against the limits, and each
    case's model, diagram and evaluation schedule are built (the model derived, or
    loaded from the cache), so that a run which fails before its first sample leaves
    no file behind.
    """
    from .simulation.diagram import build_diagram
    from .simulation.evaluate import CompiledDiagram
    from .simulation.scenario import check_limits

    check_limits(scenario, label)
    for case in cases:
        try:
            CompiledDiagram(build_diagram(scenario, case).system)
        except PosforceError as exc:
            if str(exc).startswith("scenario "):
                raise
            raise type(exc)(f"scenario {label}: {case} case: {exc}") from None
        except ValueError as exc:  # e.g. numeric_model's check of the parameters
            first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
            from .errors import ScenarioError

            raise ScenarioError(f"scenario {label}: {case} case: {first}") from None


def cmd_simulate(args) -> int:
    # the recordings are written by a process of their own, started first: it imports
    # Rerun while this one imports the rest (posforce.recording.sink)
    sink = None
    if not args.no_record:
        from .recording.sink import RecordingProcess

        try:
            sink = RecordingProcess(
                notify=lambda message: print(f"posforce simulate: {message}", file=sys.stderr))
        except OSError as exc:
            from .errors import RecordingError

            raise RecordingError(f"cannot start the recording process ({exc}); "
                                 "--no-record runs without it") from None
    claims: list = []
    try:
        code = _simulate(args, sink, claims)
    finally:
        failed = sink.end() if sink is not None else None
        for claim in claims:  # after the recordings are closed and renamed
            claim.release()
    if failed and code == 0:
        if not sink.notified:
            print(f"posforce simulate: {failed}", file=sys.stderr)
        code = EXIT_FAILED
    return code


def _simulate(args, sink, claims: list) -> int:
    scenario = _load_scenario(args.scenario)
    if args.loop:
        scenario.force_loop = args.loop
    if args.engine:
        scenario.engine = args.engine
    cases = ("nonadaptive", "adaptive") if args.case == "both" else (args.case,)
    label = args.scenario or "paper.toml"
    out = Path(args.out) if args.out else Path("logs")
    _check_out(out)  # before the model is derived or loaded
    keys = [k.strip() for k in (args.sensitivity or "").split(",") if k.strip()]
    if keys:
        from .simulation.sensitivity import key_value

        for key in keys:
            key_value(scenario, key)  # UsageError naming the key (exit 2)
    _preflight(scenario, cases, label)
    created = not out.exists()
    _make_out(out)

    from .recording.paths import claim_outputs, with_suffix
    from .report.figures import figure_paths
    from .report.summary import format_summary

    # one suffix for all of this run's files: a rerun without --force neither
    # overwrites the previous run's figures nor names its recordings apart from them;
    # claimed under a lock of the directory, so that runs into one --out at once never
    # share a name (a recording and the figures are written under temporary names)
    planned = [] if args.no_record else [out / f"{case}.rrd" for case in cases]
    if not args.no_figures:
        planned += figure_paths(out, "", adaptive="adaptive" in cases)
    if args.force:
        odd = next((p for p in planned if p.exists() and not p.is_file()), None)
        if odd is not None:
            raise UsageError(f"--force: {odd} is not a file (a directory?): cannot overwrite it")
    pids = [os.getpid()] + ([sink.proc.pid] if sink is not None else [])
    try:
        claim = claim_outputs(planned, force=args.force, pids=pids)
    except UsageError:
        _drop_if_empty(out, created)
        raise
    claims.append(claim)
    tag = claim.tag
    if tag:
        existing = next((p for p in planned if p.exists()), planned[0])
        why = "exists" if existing.exists() else "is being written by another run"
        figures = "" if args.no_figures or args.no_record else f" and its figures *{tag}.png"
        print(f"{existing} {why}: writing this run as {with_suffix(planned[0], tag)}{figures} "
              "(use --force to overwrite)", file=sys.stderr)

    runs = {}
    recorders: list = []
    code = 0
    try:
        for case in cases:
            run, recorder = _simulate_case(args, scenario, case, out / f"{case}{tag}.rrd",
                                           sink, recorders)
            if recorder is not None and recorder.kept:
                run.summary["recording"] = str(recorder.path)
            runs[case] = run
            if run.status != "completed":
                if recorder is None:
                    where = f"; computed up to t = {run.t[-1]:.2f} s" if run.t.size else ""
                elif recorder.kept and run.t.size:
                    where = f"; recorded up to t = {run.t[-1]:.2f} s in {recorder.path}"
                else:
                    where = "; nothing recorded"
                print(f"posforce simulate: {case}: {run.message}{where}", file=sys.stderr)
                code = EXIT_INTERRUPTED if run.status == "interrupted" else EXIT_FAILED
                break
        summaries = {case: run.summary for case, run in runs.items()}
        if code == 0 and not args.no_figures:
            from .report.figures import paper_figures

            paths = paper_figures(runs, out, suffix=tag)
            for s in summaries.values():
                s["figures"] = [str(p) for p in paths]
    except Exception as exc:  # noqa: BLE001 -- re-raised unless a Ctrl-C
        # outside the integration (which stops by itself and reports above): during
        # imports, the model load, the recording's set-up, the figures; an extension
        # interrupted while it initializes reports the KeyboardInterrupt as its cause
        if not is_interrupt(exc):
            raise
        return _simulate_interrupted(sink, recorders, out, created)
    except KeyboardInterrupt:
        return _simulate_interrupted(sink, recorders, out, created)
    if sink is not None and code == 0 and sink.end() is not None:
        # the recordings failed (a full disk, the recording process gone) and were
        # removed: the summary names none (cmd_simulate says why, exit 1)
        for s in summaries.values():
            s.pop("recording", None)
        _drop_if_empty(out, created)  # (cmd_simulate prints the failure, exit 1)
    if code:
        # the recording process first writes and renames what it was handed (a failed
        # run's last flush may be moments old): only then is an empty directory empty
        if sink is not None:
            sink.end()
        _drop_if_empty(out, created)
    if args.json:
        print(json.dumps(summaries, indent=1, default=float))
    else:
        print(format_summary({c: {k: v for k, v in s.items() if k != "figures"}
                              for c, s in summaries.items()}))
        if code == 0 and not args.no_figures:
            print("figures: " + ", ".join(next(iter(summaries.values()))["figures"]))
    if code == 0 and keys:
        _sensitivities(scenario, cases, keys, out, tag)
    return code


def _sensitivities(scenario, cases, keys: list[str], out: Path, tag: str) -> None:
    """--sensitivity: the table on stdout and DIR/sensitivity-CASE.csv (t, then every
    monitored signal's derivative by every key)."""
    from .progress import phase
    from .simulation.sensitivity import sensitivities, table

    for case in cases:
        with phase(f"{case}: sensitivities of the monitored signals (CVODES forward)"):
            res = sensitivities(scenario, case, keys)
        print(f"{case}: " + table(res))
        header, cols = ["t"], [res.t]
        for name, d in res.d.items():
            for i in range(d.shape[1]):
                for j, key in enumerate(keys):
                    header.append(f"d {name}[{i}] / d {key}")
                    cols.append(d[:, i, j])
        path = out / f"sensitivity-{case}{tag}.csv"
        import numpy as np

        np.savetxt(path, np.column_stack(cols), delimiter=",", header=",".join(header),
                   comments="")
        print(f"sensitivities: {path}")


def _simulate_interrupted(sink, recorders: list, out: Path, created: bool) -> int:
    """A Ctrl-C outside the integration (which stops by itself and reports): what the
    recordings were handed is on disk before the one line."""
    _ignore_sigint()
    if sink is not None:
        sink.end()
    kept = [str(r.path) for r in recorders if r.kept]
    saved = f"; kept {', '.join(kept)}" if kept else ""
    print(f"posforce simulate: interrupted{saved}", file=sys.stderr)
    _drop_if_empty(out, created)
    return EXIT_INTERRUPTED


def _simulate_case(args, scenario, case: str, path: Path, sink, recorders: list):
    """One case, recorded to ``path`` by the recording process ``sink`` unless it is None
    (--no-record); returns (run, recorder or None).

    The recorder is appended to ``recorders`` as soon as it exists and closed whatever
    happens (a recording closed before its first sample leaves no file).
    """
    from .simulation.runner import simulate

    recorder = None
    try:
        if sink is not None:
            from .recording.schema import static_metadata

            # written under a temporary name, renamed (and its claim dropped) when closed
            recorder = sink.open(path, case, static_metadata(scenario, case),
                                 spawn=args.spawn, connect=args.connect, force=args.force,
                                 partial=True)
            recorders.append(recorder)
        run = simulate(scenario, case, recorder=recorder,
                       progress=None if not args.json else False)
    finally:
        if recorder is not None:
            recorder.close()
    return run, recorder


# ------------------------------------------------------------------ theorems
def cmd_theorems(args) -> int:
    from .verification.report import run_theorems, theorem_figure

    scenario = _load_scenario(args.scenario)
    if args.engine:
        scenario.engine = args.engine
    out = Path(args.out) if args.out else Path("logs")
    _make_out(out)
    report = run_theorems(scenario)
    path = theorem_figure(report, scenario, out / "theorems.png")
    results = report["results"]
    if args.json:
        print(json.dumps([{"name": r.name, "equation": r.equation, "holds": bool(r.holds),
                           "measured": r.measured, "detail": r.detail} for r in results],
                         indent=1, default=float))
    else:
        for r in results:
            print(r)
        print()
        print("K_f sweep (nonadaptive, steady = mean over the last period):")
        print(report["sweep"].format_table())
        print(f"figure: {path}")
    # the paper's claim (34) is a finding, not a failure of the software
    expected_false = {report["sweep"].paper_claim.name}
    bad = [r.name for r in results if not r.holds and r.name not in expected_false]
    if bad:
        print(f"posforce theorems: checks that fail: {', '.join(bad)}", file=sys.stderr)
    return EXIT_FAILED if bad else 0


# ------------------------------------------------------------------ inspect / snapshot
def cmd_inspect(args) -> int:
    from .recording.reader import inspect_main

    return inspect_main(args.file, as_json=args.json)


def cmd_snapshot(args) -> int:
    from .recording.snapshot import output_problem, snapshot, time_problem

    if not Path(args.file).exists():
        raise UsageError(f"no such recording: {args.file}")
    problem = time_problem(args.file, args.time)
    if problem is not None:  # before a viewer is started: bad input, exit 2
        raise UsageError(f"--time {args.time:g}: {args.file}: {problem}")
    problem = output_problem(args.output)
    if problem is not None:  # before the viewer renders: bad input, exit 2
        raise UsageError(f"-o {args.output}: {problem}")
    path = snapshot(args.file, args.time, args.output)
    print(f"wrote {path}")
    return 0


# ------------------------------------------------------------------ sweep
def cmd_sweep(args) -> int:
    from .studies.execution import resolve_workers, run_sweep
    from .studies.sweepfile import load_sweep

    sweep = load_sweep(args.file)  # ScenarioError (exit 2) before anything is created
    out = Path(args.out) if args.out else Path("logs") / "sweeps" / sweep.name
    if args.workers is not None:
        resolve_workers(args.workers, 1)  # UsageError (exit 2): below 1 or above the cap
    if args.dry_run:
        return _sweep_dry_run(sweep, args)
    outcome = run_sweep(sweep, out, scheduler=args.scheduler, workers=args.workers,
                        resume=args.resume, record=args.record)
    c = outcome.counts
    print(f"sweep {sweep.name}: {outcome.total} points ({outcome.ran} run now on "
          f"{outcome.workers} workers, {outcome.skipped} already done): "
          f"{c.get('completed', 0)} completed, {c.get('diverged', 0)} diverged, "
          f"{c.get('failed', 0)} failed; {outcome.path}")
    if not args.no_figures:
        _sweep_figures(out, sweep)
    if c.get("failed", 0):
        print(f"posforce sweep: {c['failed']} points failed (status and reason in "
              f"{outcome.path})", file=sys.stderr)
        return EXIT_FAILED
    return 0


def _sweep_dry_run(sweep, args) -> int:
    from .studies.execution import dry_run

    info = dry_run(sweep, workers=args.workers)
    where = f"on {info['workers']} workers" if not args.scheduler else "on one worker"
    estimate = info["estimate_s"] if not args.scheduler else info["compute_s"]
    print(f"sweep {sweep.name}: {info['points']} points ({info['combinations']} grid "
          f"combinations x {info['draws']} draws x {len(info['cases'])} cases), prepared "
          f"in {info['prepare_s']:.2f} s")
    print(f"structures ({len(info['structures'])}): "
          + "; ".join(", ".join(s) for s in info["structures"][:20])
          + (" ..." if len(info["structures"]) > 20 else ""))
    print(f"compute: {info['per_point_s']:.3f} s a point (from {info['timed']} points run "
          f"here: {', '.join(info['statuses'])}), {info['compute_s']:.0f} s in all, about "
          f"{estimate:.0f} s {where}; nothing was run or written")
    return 0


def _sweep_figures(out: Path, sweep) -> None:
    from .studies.plots import sweep_figures
    from .studies.results import read_results

    paths = sweep_figures(read_results(out).to_pandas(), sweep, out)
    if paths:
        print("figures: " + ", ".join(str(p) for p in paths))


def cmd_sweep_report(args) -> int:
    from .studies.results import read_results, results_path
    from .studies.sweepfile import load_sweep

    out = Path(args.dir)
    if not (out / "sweep.toml").exists():
        raise UsageError(f"{out}: not a sweep directory (no sweep.toml)")
    sweep = load_sweep(out / "sweep.toml")
    table = read_results(out)
    counts = table.to_pandas()["status"].value_counts().to_dict()
    print(f"sweep {sweep.name}: {table.num_rows} points in {results_path(out)}: "
          + ", ".join(f"{n} {s}" for s, n in sorted(counts.items())))
    _sweep_figures(out, sweep)
    return 0


# ------------------------------------------------------------------ main
def _parser_class():
    """argparse's parser with one-line errors (argparse is imported here, inside main's
    handling of Ctrl-C, so that importing this module stays a matter of microseconds)."""
    import argparse

    class _Parser(argparse.ArgumentParser):
        def error(self, message: str):  # one line, exit 2 (argparse's default prints usage)
            print(f"{self.prog}: error: {message}", file=sys.stderr)
            raise SystemExit(EXIT_BAD_INPUT)

    return _Parser


def build_parser():
    """The ``argparse.ArgumentParser`` of the ``posforce`` command."""
    _Parser = _parser_class()
    parser = _Parser(prog="posforce", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    p = sub.add_parser("verify", help="check the model's identities and the paper's print")
    p.add_argument("--json", action="store_true", help="the paper check as a JSON list")
    p.set_defaults(func=cmd_verify)

    p = sub.add_parser("simulate", help="run the paper's scenario (both cases by default)")
    p.add_argument("--case", choices=("nonadaptive", "adaptive", "both"), default="both")
    p.add_argument("--scenario", metavar="FILE",
                   help="scenario TOML (default: the packaged paper.toml)")
    p.add_argument("--json", action="store_true", help="print the summary as JSON")
    p.add_argument("--out", metavar="DIR",
                   help="directory of recordings and figures (default logs/)")
    p.add_argument("--force", action="store_true", help="overwrite existing recordings")
    p.add_argument("--spawn", action="store_true", help="open a Rerun viewer and stream to it")
    p.add_argument("--connect", nargs="?", const="rerun+http://127.0.0.1:9876/proxy",
                   metavar="URL", help="stream to a running Rerun viewer")
    p.add_argument("--no-record", action="store_true", help="do not write .rrd recordings")
    p.add_argument("--no-figures", action="store_true", help="do not write the PNG figures")
    p.add_argument("--loop", choices=("exact", "sensor"), help="override the force loop option")
    p.add_argument("--engine", choices=("compiled", "python"),
                   help="override [simulation] engine (default compiled)")
    p.add_argument("--sensitivity", metavar="KEYS",
                   help="comma-separated numeric scenario keys (e.g. gains.Kf,gains.Gamma): "
                        "print d(final monitored signals)/d(key) by CVODES forward "
                        "sensitivities and write them to DIR/sensitivity-CASE.csv")
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("theorems", help="check the paper's theorems along trajectories")
    p.add_argument("--scenario", metavar="FILE",
                   help="scenario TOML (default: the packaged paper.toml)")
    p.add_argument("--out", metavar="DIR", help="directory of theorems.png (default logs/)")
    p.add_argument("--json", action="store_true", help="the results as JSON")
    p.add_argument("--engine", choices=("compiled", "python"),
                   help="override [simulation] engine (default compiled)")
    p.set_defaults(func=cmd_theorems)

    p = sub.add_parser("inspect", help="read a recording back, check it, print its summary")
    p.add_argument("file")
    p.add_argument("--json", action="store_true")
    p.set_defaults(func=cmd_inspect)

    p = sub.add_parser("snapshot", help="render a recording in Rerun's viewer to a PNG")
    p.add_argument("file")
    p.add_argument("--time", type=float, default=10.0, help="sim_time to show [s]")
    p.add_argument("-o", "--output", required=True, metavar="FILE.png")
    p.set_defaults(func=cmd_snapshot)

    p = sub.add_parser("sweep", help="run a sweep file's points on Dask, results in Parquet")
    p.add_argument("file", metavar="FILE",
                   help="sweep TOML, or a packaged study: kf, adaptive_startup, mismatch, "
                        "sample_period, torque_limits, unilateral, sensor_noise")
    p.add_argument("--out", metavar="DIR", help="results directory (default logs/sweeps/NAME)")
    p.add_argument("--scheduler", metavar="ADDRESS",
                   help="a running Dask scheduler (default: a LocalCluster, one worker a core)")
    p.add_argument("--workers", type=int, metavar="N",
                   help="LocalCluster worker processes (default: one per core; at most 4 a "
                        "core)")
    p.add_argument("--resume", action="store_true", help="run only the points not yet in DIR")
    p.add_argument("--record", action="store_true", help="one .rrd per point in DIR/runs/")
    p.add_argument("--no-figures", action="store_true", help="do not draw the PNG figures")
    p.add_argument("--dry-run", action="store_true",
                   help="print the point count, the structures and an estimate of the "
                        "compute time from a few points run here; run and write nothing")
    p.set_defaults(func=cmd_sweep)

    p = sub.add_parser("sweep-report", help="redraw a sweep's figures from its Parquet dataset")
    p.add_argument("dir", metavar="DIR")
    p.set_defaults(func=cmd_sweep_report)

    p = sub.add_parser("cache", help="the cache of generated and compiled code: size, prune, clear")
    what = p.add_mutually_exclusive_group()
    what.add_argument("--prune", action="store_true",
                      help="remove the least recently used modules down to POSFORCE_CACHE_MAX_MB")
    what.add_argument("--clear", action="store_true",
                      help="remove every generated module (generated and compiled again on use)")
    p.set_defaults(func=cmd_cache)
    return parser


# ------------------------------------------------------------------ cache
def cmd_cache(args) -> int:
    from .derivation import cache, codegen

    where = codegen.cache_dir()
    bound = cache.cache_bound()  # a bad POSFORCE_CACHE_MAX_MB is bad input (exit 2)
    if args.clear:
        n, freed = cache.clear_cache(where)
        print(f"{where}: removed {n} generated modules, {freed / 1e6:.1f} MB")
        return 0
    if args.prune:
        removed = cache.prune_cache(where)
        print(f"{where}: removed {len(removed)} least recently used modules")
    entries = cache.cache_entries(where)
    size = sum(e[3] for e in entries)
    print(f"{where}: {len(entries)} generated modules, {size / 1e6:.1f} MB "
          f"(bound {bound / 1e6:.0f} MB, POSFORCE_CACHE_MAX_MB; modules used in the last "
          f"{cache.CACHE_GRACE_S / 3600:.0f} h are kept)")
    return 0


#: whether :func:`main` runs as the process's program (the console script, ``python -m
#: posforce``), set by them: only then does a Ctrl-C leave SIGINT ignored for the exit
PROGRAM = False


def _ignore_sigint() -> None:
    """After a Ctrl-C: ignore a second one while the process reports it and exits (only
    when :data:`PROGRAM`: a process that called :func:`main` as a function keeps its own
    handler), and make sure the exit status is 130.

    CPython ends a process with SIGINT (status -2, not 130) when a KeyboardInterrupt
    once left code that an extension module ran through ``PyRun_*`` (some do, while
    they are imported), even if the interrupt was caught later; the next statement run
    through the same API clears that flag, so an empty one is run.
    """
    import signal

    if PROGRAM:  # a caller's process keeps its handler: main() called as a function
        try:
            signal.signal(signal.SIGINT, signal.SIG_IGN)
        except ValueError:  # not the main thread
            pass
    try:
        import ctypes

        ctypes.pythonapi.PyRun_SimpleString(b"pass")
    except (ImportError, AttributeError, OSError):  # no ctypes: the status may be -2
        pass


def main(argv: list[str] | None = None) -> int:
    """The ``posforce`` command; returns its exit status.

    Ctrl-C at any moment (while modules load, the model is derived or loaded, a
    recording is set up, the run integrates, figures are drawn, a snapshot is
    taken) exits 130 with one line on stderr and no traceback; what was computed
    and recorded stays readable.
    """
    command = None
    try:
        args = build_parser().parse_args(argv)
        command = args.command
        return args.func(args)
    except PosforceError as exc:
        if exc.exit_code != EXIT_INTERRUPTED and is_interrupt(exc):
            # e.g. a scenario check interrupted while it ran (a SweepInterrupted says more)
            return _interrupted(command)
        if os.environ.get("POSFORCE_DEBUG"):
            raise
        kind = "error: " if exc.exit_code == EXIT_BAD_INPUT else ""
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"posforce {command}: {kind}{first}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        return _interrupted(command)
    except BrokenPipeError:  # e.g. `posforce inspect F --json | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0
    except Exception as exc:  # noqa: BLE001 -- re-raised unless a Ctrl-C
        # a Ctrl-C that reached us as another exception: an extension interrupted while
        # it initializes (ImportError: initialization failed), a compiled function's
        # SystemError; anything else is a programming error and surfaces
        if not is_interrupt(exc):
            raise
        return _interrupted(command)


def _interrupted(command: str | None) -> int:
    """The one line of a Ctrl-C outside a run, and its exit status."""
    _ignore_sigint()
    print(f"posforce{' ' + command if command else ''}: interrupted", file=sys.stderr)
    return EXIT_INTERRUPTED


def console() -> None:
    """The console script: :func:`main`, then exit with its status.

    Two settings of the cyclic garbage collector, for a short process that imports
    python-control, SciPy, matplotlib and CasADi (about 120 000 objects the collector
    tracks): full collections only after 100 collections of the middle generation
    instead of 10 (a warm ``simulate --case both --no-figures --no-record`` otherwise
    makes 3 full collections instead of 1, 0.05-0.08 s of CPU each; the young
    generations are still collected as usual), and, before the interpreter shuts down,
    every object frozen out of the collector (``gc.freeze``: its final collections
    would cost about as much again, for memory the process returns anyway).  Modules are
    still torn down and ``atexit`` handlers still run (every file is closed by then).
    """
    young, middle, _ = gc.get_threshold()
    gc.set_threshold(young, middle, 100)
    global PROGRAM
    PROGRAM = True
    code = main()
    gc.freeze()
    sys.exit(code)


if __name__ == "__main__":
    console()
