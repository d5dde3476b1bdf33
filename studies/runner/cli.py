"""Command line: ``python -m studies list | run NAME... | all | case NAME``.

Exit status (every status but 0 prints one line on stderr, never a traceback;
``--debug`` adds the traceback):
  0    done: ``case`` converged; ``run``/``all`` wrote every study (cases that did not
       converge are rows marked in its tables);
  1    ``case``: the case did not converge (or failed), its JSON on stdout says why;
  2    bad input: the line names the parameter and its valid range or type;
  3    environment or I/O: the line names the file, address or tool, and the remedy;
  130  interrupted (Ctrl-C, SIGTERM): nothing unfinished is stored; ``run`` resumes.
"""

from __future__ import annotations

import argparse
import errno
import json
import math
import os
import sqlite3
import sys
import threading
import time
import traceback
import warnings
from concurrent.futures import Future, ProcessPoolExecutor
from concurrent.futures import wait as futures_wait
from contextlib import ExitStack
from pathlib import Path

from models.scenario import ELASTIC_KEYS
from ocp.problems.orbit_raising import MAX_STEPS, MIN_STEPS
from ocp.shooting import MAX_INTERVALS
from studies import load_all, load_case
from studies.runner.engine import CaseEngine, CaseStore, EnvironmentFault, code_version, json_ready
from studies.runner.executors import StoredOnly, dask_executor
from studies.runner.inputs import check_interface, from_json, resolve_mission, scenario_arguments
from studies.runner.lifecycle import (
    POLL_S,
    case_running,
    check_interrupt,
    install_interrupt_handlers,
    report_interrupt,
    restore_interrupt_handlers,
    worker_init,
)
from studies.runner.registry import CASE_COMMANDS, STUDIES, StudyContext, get_study

SIZE_BOUNDS = {
    "intervals": (2, MAX_INTERVALS, "the NLP and its time grow with N (N = 2000: about 3.5 s and 190 MB) and "
                                    "the mesh study converges by N = 400"),
    "steps_per_revolution": (MIN_STEPS["rk4"], MAX_STEPS, "RK4 is unstable below 8 steps per revolution, and "
                             "above 512 only memory grows (every node of 16 revolutions is kept)"),
    "jobs": (1, 4 * (os.cpu_count() or 1), "more than 4 processes per core (about 160 MB each) "
                                           "only add memory"),
    "sample": (0, 9999, "the case draws every sample up to its row, with the sensor noise of every "
                        "control step; the studies use at most 2000"),
    "seed": (0, 2**32 - 1, "a seed of numpy's generator"),
}
"""Option dest -> (lowest, highest, reason): the bounds of every size given on the command line (the
API's own where it has one: :data:`ocp.shooting.MAX_INTERVALS`, :data:`MAX_STEPS`)."""

INTERRUPTED = {"case": "interrupted: the case was not finished, nothing was stored",
               "run": "interrupted: the cases finished so far are stored; run again to resume"}


class _Parser(argparse.ArgumentParser):
    """argparse with its errors raised as bad input (one line, exit 2), not printed with the usage."""

    def error(self, message):
        raise ValueError(f"{self.prog}: {message}")


def _parser() -> argparse.ArgumentParser:
    exits = {"epilog": __doc__.split("\n", 2)[2], "formatter_class": argparse.RawDescriptionHelpFormatter}
    parser = _Parser(prog="python -m studies", description=__doc__.split("\n")[0], **exits)
    parser.add_argument("--debug", action="store_true", help="show the traceback of an error")
    sub = parser.add_subparsers(dest="command", required=True)
    sub.add_parser("list", help="list the studies and what each reproduces")
    for name, help_text in (("run", "run the named studies"), ("all", "run every study")):
        p = sub.add_parser(name, help=help_text, **exits)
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
        p.add_argument("--replot", action="store_true", help="redraw figures and tables from the stored "
                       "cases only (exit 3 if a case is not stored)")
        p.add_argument("--tether", choices=("rigid", "elastic"), default="rigid",
                       help="tether model of the true system, for the studies that take one "
                            "(closed_loop; default rigid)")
        p.add_argument("--plant", choices=("paper", "massive"), default="paper",
                       help="the system that flies the deployments, for the studies that take one "
                            "(dispersion, elastic_effect): the paper's massless tether (default) or the "
                            "massive plant (models.massive)")
        scenario_arguments(p)
    case = sub.add_parser("case", help="solve one case and print it as JSON")
    case_sub = case.add_subparsers(dest="case_name", required=True)
    for cmd in CASE_COMMANDS.values():
        p = case_sub.add_parser(cmd.name, help=cmd.help, **exits)
        cmd.add_arguments(p)
        scenario_arguments(p)
        p.add_argument("--from-json", metavar="FILE", help="re-run the case a 'case' JSON output echoes")
    return parser


def _check_sizes(args) -> None:
    """Every number given is finite, and every size within :data:`SIZE_BOUNDS` (bad input otherwise)."""
    for dest, value in vars(args).items():
        option = "--" + dest.replace("_", "-")
        if isinstance(value, float) and not math.isfinite(value):
            raise ValueError(f"{option} must be a finite number, got {value}")
        if dest in SIZE_BOUNDS and value is not None:
            lo, hi, reason = SIZE_BOUNDS[dest]
            if not lo <= value <= hi:
                raise ValueError(f"{option} must be in [{lo}, {hi}] ({reason}), got {value}")


def _out_folder(text: str) -> Path:
    """The ``--out`` folder: not empty, not a file (bad input); created if missing."""
    if not text.strip():
        raise ValueError("--out must name a folder, got an empty string")
    out = Path(text)
    if out.exists() and not out.is_dir():
        raise ValueError(f"--out {text!r} is a file, not a folder")
    return out


def _run_studies(names: list[str], args) -> int:
    studies = [get_study(n) for n in names]  # refuse unknown names before any work
    if args.mission not in (None, "paper"):
        if args.command == "all":
            studies = [st for st in studies if not st.paper_only]
        refused = [f"{st.name} ({st.paper_only})" for st in studies if st.paper_only]
        if refused:
            raise ValueError(f"--mission {args.mission}: {'; '.join(refused)}")
    for option, default, attr, only in (("tether", "rigid", "tethers", "take(s) the rigid tether only"),
                                        ("plant", "paper", "plants", "fly(ies) the paper's plant only")):
        value = getattr(args, option)
        if value == default:
            continue
        if args.command == "all":  # all runs the studies that take it; run refuses the others
            studies = [st for st in studies if value in getattr(st, attr)]
        refused = [st.name for st in studies if value not in getattr(st, attr)]
        if refused:
            takes = [n for n, st in STUDIES.items() if value in getattr(st, attr)]
            raise ValueError(f"--{option} {value}: {', '.join(refused)} {only}; "
                             f"the studies that take it: {', '.join(takes)}")
    from studies.runner.output import remove_stale  # files, tables and figures: imported by run and all only

    keys = frozenset().union(*(st.keys | (ELASTIC_KEYS if args.tether != "rigid" else frozenset())
                              for st in studies))
    mission = resolve_mission(args, keys, "the studies " + ", ".join(st.name for st in studies))
    check_interface(studies, mission)
    out = _out_folder(args.out)
    with ExitStack() as stack:
        executor = stack.enter_context(dask_executor(args.scheduler)) if args.scheduler else None
        executor = StoredOnly(out / ".cases.sqlite") if args.replot else executor
        store = CaseStore(out / ".cases.sqlite", fresh=args.fresh)
        stack.callback(store.close)
        if store.moved_aside:
            print(f"warning: {store.moved_aside}", file=sys.stderr)
        remove_stale(out)
        engine = stack.enter_context(CaseEngine(store, jobs=args.jobs, fresh=args.fresh, quiet=args.quiet,
                                                executor=executor))
        writer = None
        if args.jobs > 1 or args.scheduler:  # one process writes while the next study computes; a
            # replot computes nothing, so it draws on every job (the index once, at the end)
            writers = args.jobs if args.replot and not args.scheduler else 1
            writer = stack.enter_context(ProcessPoolExecutor(writers, initializer=worker_init,
                                                             initargs=(os.getpid(),)))
        _run_each(studies, mission, engine, out, args, writer)
    if not args.quiet:
        print(f"index: {out / 'index.md'}", file=sys.stderr)
    return 0


def _run_each(studies, mission, engine, out, args, writer) -> None:
    """Run the studies in turn; each one's folder and the index are written by ``writer`` (a
    process, so figures are drawn while the next study computes) or here when there is none.  A
    replot with a writer runs each whole study there (its cases from the store, its tables and
    figures), so the studies are drawn in parallel and the index is written once, at the end."""
    from studies.runner.output import write_index, write_study_and_index
    in_writer = args.replot and writer is not None
    written = []  # (study, future folder, (cases, wall time)) not yet reported, in study order; a
    # replot's future holds all three
    replots = {st.name: writer.submit(replot_study, out, st.name, mission, args)
               for st in sorted(studies, key=lambda st: -_figure_count(out / st.name))} if in_writer else {}
    for st in studies:
        check_interrupt(None)
        if not args.quiet:
            print(f"[{st.name}] {st.title}", file=sys.stderr)
        if in_writer:  # the studies with the most figures first: the last to finish are short
            done, study = replots[st.name], None
        else:
            output, manifest = _study_output(st, mission, engine, args)
            work = (write_study_and_index, out, st.name, output, manifest, not args.replot)
            if writer is None:
                done = Future()
                try:
                    done.set_result(work[0](*work[1:]))
                except OSError as exc:
                    raise _write_fault(exc, out, st.name) from None
            else:
                done = writer.submit(*work)
            study = (output.cases, manifest["wall_time_s"])
        written.append((st, done, study))
        written = _report_written(written, args.quiet, wait=False, out=out)
    _report_written(written, args.quiet, wait=True, out=out)
    if args.replot:
        try:
            write_index(out)
        except OSError as exc:
            raise _write_fault(exc, out, "index") from None


def _figure_count(folder: Path) -> int:
    """How many figures the study folder's manifest lists (0 without a readable one)."""
    try:
        return len(json.loads((folder / "manifest.json").read_text()).get("figures", []))
    except (OSError, ValueError, AttributeError):
        return 0


def _study_output(st, mission, engine, args):
    """Study ``st`` run on ``engine``: its output and its manifest."""
    from studies.runner.output import git_revision, versions
    start = time.perf_counter()
    scenario = mission.scenario
    ctx = StudyContext(scenario, args.quick, engine, st.name, fine=args.fine, tether=args.tether,
                       plant=args.plant, mission=mission)
    output = st.run(ctx)
    engine.end_study()
    manifest = {
        "study": st.name, "title": st.title, "reproduces": st.reproduces,
        "scenario": scenario.to_dict(), "mission": mission.to_dict(), "warnings": mission.warnings(),
        "quick": args.quick, "fine": args.fine, "tether": args.tether, "plant": args.plant,
        "jobs": None if args.scheduler else args.jobs, "scheduler": args.scheduler,
        "versions": versions(), "git_revision": git_revision(), "code_version": code_version(),
        "wall_time_s": time.perf_counter() - start,
    }
    return output, manifest


def replot_study(out: Path, name: str, mission, args) -> tuple[Path, list[dict], float]:
    """``run --replot`` of study ``name`` in a writer process: its cases from the store in ``out`` (none
    computed), its folder written; the folder, the cases and the study's wall time, s."""
    from studies.runner.output import write_study_and_index
    path = out / ".cases.sqlite"
    store = CaseStore(path)
    try:
        with CaseEngine(store, jobs=1, quiet=True, executor=StoredOnly(path)) as engine:
            output, manifest = _study_output(get_study(name), mission, engine, args)
    finally:
        store.close()
    return write_study_and_index(out, name, output, manifest, False), output.cases, manifest["wall_time_s"]


def _write_fault(exc: OSError, out: Path, name: str) -> EnvironmentFault:
    """A failed write of study ``name`` as an environment fault naming the file and its remedy."""
    space = exc.errno in (errno.ENOSPC, errno.EFBIG, errno.EDQUOT)
    remedy = "free disk space (or raise the file-size limit)" if space else "check the folder is writable"
    return EnvironmentFault(f"cannot write study {name!r} into {exc.filename or out / name}: "
                            f"{exc.strerror or exc}; {remedy}, then run again (finished cases are stored)")


def _report_written(written: list, quiet: bool, wait: bool, out: Path) -> list:
    """Report the written studies in order (a write's error is raised here); the rest stay."""
    from studies.runner.output import case_counts
    while written and (wait or written[0][1].done()):
        st, done, study = written.pop(0)
        while not done.done():  # a safe point for a remembered signal every POLL_S
            check_interrupt(None)
            futures_wait([done], timeout=POLL_S)
        try:
            result = done.result()
        except OSError as exc:
            raise _write_fault(exc, out, st.name) from None
        folder, cases, wall_time_s = result if study is None else (result, *study)
        if not quiet:
            print(f"[{st.name}] {case_counts(cases)}, {wall_time_s:.1f} s -> {folder}", file=sys.stderr)
    return written


def main(argv: list[str] | None = None) -> int:
    """Entry point; returns the process exit status (see module doc)."""
    argv = sys.argv[1:] if argv is None else list(argv)
    command = "case" if argv[:1] == ["case"] else "run"
    main_thread = threading.current_thread() is threading.main_thread()
    handlers = install_interrupt_handlers(INTERRUPTED[command]) if main_thread else {}
    warnings.formatwarning = lambda message, *rest, **kw: f"warning: {message}\n"
    try:
        return _dispatch(argv)
    except KeyboardInterrupt:
        report_interrupt(INTERRUPTED[command])
        return 130
    except Exception as exc:
        code, line = _classify(exc)
        print(" ".join(line.split())[:600], file=sys.stderr)
        if "--debug" in argv:
            traceback.print_exc()
        return code
    finally:
        if main_thread:
            restore_interrupt_handlers(handlers)


def _classify(exc: Exception) -> tuple[int, str]:
    """Exit status and one line for an exception that ended the command (see module doc)."""
    if isinstance(exc, EnvironmentFault):
        return 3, f"error: {exc}"
    if isinstance(exc, sqlite3.Error):
        return 3, f"error: case store: {exc}; run again with --fresh"
    if isinstance(exc, MemoryError):
        return 3, "error: out of memory; use smaller sizes or fewer --jobs"
    if isinstance(exc, OSError):
        what = f"cannot use {exc.filename!r}" if exc.filename else f"I/O error ({type(exc).__name__})"
        return 3, f"error: {what}: {exc.strerror or exc}; check --out is writable and has space"
    if isinstance(exc, (ValueError, TypeError)):
        return 2, f"error: {exc}"
    return 1, f"failed: {type(exc).__name__}: {exc} (--debug shows the traceback)"


def _dispatch(argv: list[str]) -> int:
    rest = [a for a in argv if a != "--debug"]
    if rest[:1] == ["case"]:  # only the module of the case asked for: no other study's tables or figures
        load_case(rest[1] if len(rest) > 1 else "")
    else:
        load_all()
    args = _parser().parse_args(argv)
    _check_sizes(args)
    check_interrupt(None)
    if args.command == "list":
        width = max((len(n) for n in STUDIES), default=0)
        for st in STUDIES.values():
            print(f"{st.name:<{width}}  {st.title}  [{st.reproduces}]")
        return 0
    if args.command in ("run", "all"):
        return _run_studies(args.names if args.command == "run" else list(STUDIES), args)
    cmd = CASE_COMMANDS[args.case_name]
    if cmd.paper_only and args.mission not in (None, "paper"):
        raise ValueError(f"--mission {args.mission}: case {cmd.name} ({cmd.paper_only})")
    if args.from_json:
        args = from_json(args)
    else:
        used = cmd.keys | (ELASTIC_KEYS if getattr(args, "tether", "rigid") == "elastic" else frozenset())
        arguments = {k: v for k, v in vars(args).items() if k not in ("command", "debug", "from_json")}
        args.mission = resolve_mission(args, used, f"case {cmd.name}")
        args.inputs = {"command": cmd.name, "arguments": arguments}
    with case_running():
        try:
            record = cmd.run(args, args.mission.scenario)
        except (ValueError, TypeError, OSError, sqlite3.Error, MemoryError, EnvironmentFault):
            raise  # bad input, the environment: their own exit status
        except Exception as exc:  # the case itself failed: its JSON says so, as a study's table row would
            record = {"status": "failed", "reason": f"{type(exc).__name__}: {exc}"}
    check_interrupt(record)
    record["inputs"] = {**args.inputs, "mission": args.mission.to_dict()}
    record["warnings"] = args.mission.warnings()
    print(json.dumps(json_ready(record), indent=2, allow_nan=False))
    if record.get("status") != "converged":
        reason = " ".join(str(record.get("reason", "see JSON")).split())
        print(f"{record.get('status', 'failed').replace('_', ' ')}: {reason}", file=sys.stderr)
        return 1
    return 0


def cli() -> None:
    """The ``tether-studies`` console script and ``python -m studies``: :func:`main` on the command line's
    arguments, figures drawn off-screen (Agg), exit with its status."""
    os.environ.setdefault("MPLBACKEND", "Agg")
    status = main()
    if status == 130:  # interrupted, and everything finished is stored (files atomically): skip the
        # interpreter's finalization (pools joined, solvers freed), 10-17 s at load 19 (bench_interrupt)
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(130)
    sys.exit(status)
