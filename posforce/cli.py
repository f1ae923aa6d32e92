"""The ``posforce`` command: verify the model, simulate the paper, inspect recordings.

    posforce verify   [--json]
    posforce simulate [--case nonadaptive|adaptive|both] [--scenario FILE] [--json]
                      [--out DIR] [--force] [--spawn] [--connect [URL]] [--no-record]
                      [--no-figures] [--loop exact|sensor]
    posforce theorems [--scenario FILE] [--out DIR] [--json]
    posforce inspect  FILE.rrd [--json]
    posforce snapshot FILE.rrd --time T -o FILE.png

Bad input gets one line on stderr and exit status 2; a run stopped by Ctrl-C
exits 130 and one that fails midway exits 1, both keeping what they recorded.
Errors are :class:`posforce.errors.PosforceError`s, mapped to exit codes here;
anything else is a programming error and surfaces as a traceback.  Set
POSFORCE_DEBUG=1 for the traceback of a PosforceError too.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
from pathlib import Path

from .errors import EXIT_BAD_INPUT, EXIT_FAILED, EXIT_INTERRUPTED, PosforceError, UsageError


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


def cmd_simulate(args) -> int:
    scenario = _load_scenario(args.scenario)
    if args.loop:
        scenario.force_loop = args.loop
    cases = ("nonadaptive", "adaptive") if args.case == "both" else (args.case,)
    out = Path(args.out) if args.out else Path("logs")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:  # e.g. --out names an existing file: bad input, not a failure
        raise UsageError(f"--out {out}: cannot create the directory "
                         f"({exc.strerror or type(exc).__name__})") from None

    from .report.summary import format_summary
    from .simulation.runner import simulate

    runs = {}
    code = 0
    for case in cases:
        recorder = None
        if not args.no_record:
            from .recording.schema import static_metadata
            from .recording.writer import open_recording

            recorder = open_recording(out / f"{case}.rrd", case, static_metadata(scenario, case),
                                      spawn=args.spawn, connect=args.connect, force=args.force)
        run = simulate(scenario, case, recorder=recorder, progress=None if not args.json else False)
        if recorder is not None:
            run.summary["recording"] = str(recorder.path)
        runs[case] = run
        if run.status != "completed":
            where = f"; recorded up to t = {run.t[-1]:.2f} s" if run.t.size else ""
            saved = f" in {recorder.path}" if recorder is not None else ""
            print(f"posforce simulate: {case}: {run.message}{where}{saved}", file=sys.stderr)
            code = EXIT_INTERRUPTED if run.status == "interrupted" else EXIT_FAILED
            break
    summaries = {case: run.summary for case, run in runs.items()}
    if code == 0 and not args.no_figures:
        from .report.figures import paper_figures

        paths = paper_figures(runs, out)
        for s in summaries.values():
            s["figures"] = [str(p) for p in paths]
    if args.json:
        print(json.dumps(summaries, indent=1, default=float))
    else:
        print(format_summary({c: {k: v for k, v in s.items() if k != "figures"}
                              for c, s in summaries.items()}))
        if code == 0 and not args.no_figures:
            print("figures: " + ", ".join(next(iter(summaries.values()))["figures"]))
    return code


# ------------------------------------------------------------------ theorems
def cmd_theorems(args) -> int:
    from .verification.report import run_theorems, theorem_figure

    scenario = _load_scenario(args.scenario)
    out = Path(args.out) if args.out else Path("logs")
    try:
        out.mkdir(parents=True, exist_ok=True)
    except OSError as exc:
        raise UsageError(f"--out {out}: cannot create the directory "
                         f"({exc.strerror or type(exc).__name__})") from None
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
    from .recording.snapshot import snapshot

    if not Path(args.file).exists():
        raise UsageError(f"no such recording: {args.file}")
    path = snapshot(args.file, args.time, args.output)
    print(f"wrote {path}")
    return 0


# ------------------------------------------------------------------ main
class _Parser(argparse.ArgumentParser):
    def error(self, message: str):  # one line, exit 2 (argparse's default prints usage)
        print(f"{self.prog}: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_BAD_INPUT)


def build_parser() -> argparse.ArgumentParser:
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
    p.set_defaults(func=cmd_simulate)

    p = sub.add_parser("theorems", help="check the paper's theorems along trajectories")
    p.add_argument("--scenario", metavar="FILE",
                   help="scenario TOML (default: the packaged paper.toml)")
    p.add_argument("--out", metavar="DIR", help="directory of theorems.png (default logs/)")
    p.add_argument("--json", action="store_true", help="the results as JSON")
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
    return parser


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    try:
        return args.func(args)
    except PosforceError as exc:
        if os.environ.get("POSFORCE_DEBUG"):
            raise
        kind = "error: " if exc.exit_code == EXIT_BAD_INPUT else ""
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        print(f"posforce {args.command}: {kind}{first}", file=sys.stderr)
        return exc.exit_code
    except KeyboardInterrupt:
        print(f"posforce {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPTED
    except BrokenPipeError:  # e.g. `posforce inspect F --json | head`
        os.dup2(os.open(os.devnull, os.O_WRONLY), sys.stdout.fileno())
        return 0


if __name__ == "__main__":
    sys.exit(main())
