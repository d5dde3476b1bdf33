"""Command line: ``python -m studies list | run NAME... | all | case NAME``.

Bad input (an unknown study or scenario key, a value outside its range) exits
with status 2 and a one-line reason on stderr; ``case`` exits 0 when the case
converged and 1 when it did not, printing one JSON object either way.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from contextlib import ExitStack, contextmanager
from pathlib import Path

from models.scenario import Scenario
from studies import load_all
from studies.engine import CaseEngine, CaseStore, code_version, json_ready
from studies.output import case_counts, git_revision, versions, write_index, write_study
from studies.registry import CASE_COMMANDS, STUDIES, StudyContext, get_study


def _scenario_args(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--scenario", metavar="FILE", help="TOML file of scenario keys")
    parser.add_argument("--set", metavar="KEY=VALUE", action="append", default=[],
                        help="override one scenario key (repeatable)")


def _parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="python -m studies", description=__doc__.split("\n")[0])
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the studies and what each reproduces")
    for name, help_text in (("run", "run the named studies"), ("all", "run every study")):
        p = sub.add_parser(name, help=help_text)
        if name == "run":
            p.add_argument("names", nargs="+", metavar="NAME")
        p.add_argument("--out", default="results", help="output folder (default: results)")
        size = p.add_mutually_exclusive_group()
        size.add_argument("--quick", action="store_true", help="small grids, for a smoke run")
        size.add_argument("--fine", action="store_true",
                          help="finer grids where a study has them (circular: 25 km x 0.5 km)")
        p.add_argument("--quiet", action="store_true", help="no progress display")
        p.add_argument("--jobs", type=int, default=os.cpu_count() or 1,
                       help="local worker processes (default: all cores, %(default)s here)")
        p.add_argument("--scheduler", metavar="ADDRESS", default=os.environ.get("DASK_SCHEDULER_ADDRESS"),
                       help="run the cases on this Dask distributed scheduler instead of local "
                            "processes (default: $DASK_SCHEDULER_ADDRESS; needs the 'dask' extra)")
        p.add_argument("--fresh", action="store_true", help="ignore stored cases and recompute")
        _scenario_args(p)
    case = sub.add_parser("case", help="solve one case and print it as JSON")
    case_sub = case.add_subparsers(dest="case_name", required=True)
    for cmd in CASE_COMMANDS.values():
        p = case_sub.add_parser(cmd.name, help=cmd.help)
        cmd.add_arguments(p)
        _scenario_args(p)
    return parser


def _scenario(args) -> Scenario:
    scenario = Scenario.from_toml(args.scenario) if args.scenario else Scenario()
    return scenario.with_assignments(args.set)


def _run_studies(names: list[str], args) -> int:
    studies = [get_study(n) for n in names]  # refuse unknown names before any work
    scenario = _scenario(args)
    if args.jobs < 1:
        raise ValueError(f"--jobs must be >= 1, got {args.jobs}")
    out = Path(args.out)
    with ExitStack() as stack:
        executor = stack.enter_context(_dask_executor(args.scheduler)) if args.scheduler else None
        engine = stack.enter_context(CaseEngine(CaseStore(out / ".cases.sqlite"), jobs=args.jobs,
                                                fresh=args.fresh, quiet=args.quiet, executor=executor))
        _run_each(studies, scenario, engine, out, args)
    index = write_index(out)
    if not args.quiet:
        print(f"index: {index}", file=sys.stderr)
    return 0


@contextmanager
def _dask_executor(address: str):
    """A concurrent.futures executor on the Dask scheduler at ``address``."""
    try:
        from distributed import Client
    except ImportError as exc:
        raise ValueError("--scheduler needs Dask: pip install 'tether-lowthrust-ocp[dask]'") from exc
    with Client(address) as client:
        executor = client.get_executor(pure=False)
        try:
            yield executor
        finally:
            executor.shutdown(wait=False)


def _run_each(studies, scenario, engine, out, args) -> None:
    for st in studies:
        start = time.perf_counter()
        if not args.quiet:
            print(f"[{st.name}] {st.title}", file=sys.stderr)
        output = st.run(StudyContext(scenario, args.quick, engine, st.name, fine=args.fine))
        engine.end_study()
        manifest = {
            "study": st.name, "title": st.title, "reproduces": st.reproduces,
            "scenario": scenario.to_dict(), "quick": args.quick, "fine": args.fine,
            "jobs": None if args.scheduler else args.jobs, "scheduler": args.scheduler,
            "versions": versions(), "git_revision": git_revision(), "code_version": code_version(),
            "wall_time_s": time.perf_counter() - start,
        }
        folder = write_study(out, st, output, manifest)
        if not args.quiet:
            print(f"[{st.name}] {case_counts(output.cases)}, {manifest['wall_time_s']:.1f} s -> {folder}",
                  file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit status."""
    load_all()
    args = _parser().parse_args(argv)
    try:
        if args.command == "list":
            width = max((len(n) for n in STUDIES), default=0)
            for st in STUDIES.values():
                print(f"{st.name:<{width}}  {st.title}  [{st.reproduces}]")
            return 0
        if args.command in ("run", "all"):
            return _run_studies(args.names if args.command == "run" else list(STUDIES), args)
        record = CASE_COMMANDS[args.case_name].run(args, _scenario(args))
        print(json.dumps(json_ready(record), indent=2, allow_nan=False))
        if record.get("status") != "converged":
            print(f"{record.get('status', 'failed').replace('_', ' ')}: {record.get('reason', 'see JSON')}",
                  file=sys.stderr)
            return 1
        return 0
    except (ValueError, TypeError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        print("interrupted: finished cases are stored; run again to resume", file=sys.stderr)
        return 130


if __name__ == "__main__":
    os.environ.setdefault("MPLBACKEND", "Agg")
    sys.exit(main())
