"""Command line: ``python -m pipeline {run,evaluate,tables,figures} ...``.

``run`` and ``evaluate`` take Hydra overrides; the whole sweep is composed and validated first,
so a bad override stops everything before any job starts.
"""

from __future__ import annotations

import os
import signal
import socket
import sys


def _interrupted_while_starting(signum, frame) -> None:
    # Ctrl-C during the imports: nothing has been written yet, so there is nothing to keep
    print("\ninterrupted while starting; nothing was run", file=sys.stderr, flush=True)
    os._exit(130)


if __name__ == "__main__":
    signal.signal(signal.SIGINT, _interrupted_while_starting)

import contextlib  # noqa: E402
import gc  # noqa: E402
import logging  # noqa: E402
import time  # noqa: E402
from pathlib import Path  # noqa: E402

import hydra  # noqa: E402
from hydra.core.hydra_config import HydraConfig  # noqa: E402
from omegaconf import DictConfig  # noqa: E402

from . import sweep  # noqa: E402
from .config import register_schemas  # noqa: E402
from .io import is_storage_error, storage_message  # noqa: E402
from .isolation import LAUNCHER_HOST_ENV, LAUNCHER_PID_ENV, launcher_is_local  # noqa: E402
from .launch import (clean_stale, compile_kernels, launch_takes_workers, planned_sweep, start_workers,  # noqa: E402
                     stop_workers)
from .locks import FolderBusy, FolderLock  # noqa: E402
from .progress import ProgressMonitor  # noqa: E402

USAGE = """usage: {prog} COMMAND ...

commands:
  run [-m] [-v] [KEY=VALUE ...]            tune controller gains (Hydra overrides)
  evaluate [-v] 'gains=[c1,c2,Q,K]' [KEY=VALUE ...]
                                           simulate one gain set
  tables DIR... [--out DIR] [--metrics FILE.json]
                                           Tables II/III
  figures DIR... [--out DIR]               Figures 2-4, convergence, heat maps
  report DIR... [--fair DIR...] [--robustness DIR...] [--baselines DIR...] [--out DIR]
                                           the paper's claims tested over seeds
  record DIR [--out FILE]                  the sweep's jobs in one Rerun recording (DIR/sweep.rrd)

options of run and evaluate:
  -m, --multirun   run: a sweep (comma lists, range(), experiment=...), jobs in parallel
  -v, --verbose    show the jobs' INFO lines (each iteration's best SSE) and Hydra's launch
                   lines on the console too; they are always in each job's job.log

  {prog} run --help                    every config key and group (Hydra's help)
  {prog} tables --help                 the options of tables (also figures, report)
  eval "$({prog} run -sc install=bash)"   tab completion of commands, keys and groups (bash)
"""

# What -v adds: the console handlers of conf/hydra/job_logging/pipeline.yaml (the jobs) and
# conf/hydra/hydra_logging/pipeline.yaml (the launcher) at INFO instead of WARNING.
VERBOSE_OVERRIDES = ("hydra.job_logging.handlers.console.level=INFO",
                     "hydra.hydra_logging.handlers.console.level=INFO")
COMMANDS = ("run", "evaluate", "tables", "figures", "report", "record")


def _prog() -> str:
    """How the user called us: ``eha-tune`` (the console script) or ``python -m pipeline``."""
    return "eha-tune" if Path(sys.argv[0]).name == "eha-tune" else "python -m pipeline"


log = logging.getLogger("pipeline")
register_schemas()
# conf/ as an absolute path: Hydra takes a relative config_path relative to this file only when
# it runs as __main__ (python -m pipeline); imported by the eha-tune script, it would look for
# a python package named conf.
CONF_DIR = sweep.CONF_DIR
#: How long a stopped sweep waits, in all, for its killed jobs' children to let go of their folders
#: before it removes the temporary files their writes left (a child dies with its worker).
STOPPED_JOBS_WAIT_S = 5.0


class SweepStop(KeyboardInterrupt):
    """Raised in the launching process to end a sweep early (a job cannot write its results).

    A KeyboardInterrupt, so that joblib and Hydra stop the sweep the way they handle Ctrl-C."""


def _stop_on_signal(signum, frame) -> None:
    raise SweepStop("a job could not write its results or found its folder busy (see above)")


@hydra.main(config_path=str(CONF_DIR), config_name="config", version_base="1.3")
def run_app(cfg: DictConfig) -> dict:
    """Hydra entry point of one tuning job; the work is in :func:`pipeline.job.run_job`."""
    from .io import StorageError
    from .job import run_job

    try:
        return run_job(cfg, HydraConfig.get().runtime.output_dir)
    except (StorageError, FolderBusy) as exc:
        # Every later job would fail alike (a full disk) or collide: stop the sweep now.
        print(f"error: {exc}", file=sys.stderr, flush=True)
        launcher = os.environ.get(LAUNCHER_PID_ENV)
        if not launcher or int(launcher) == os.getpid():
            raise SweepStop(str(exc)) from None
        if launcher_is_local():  # elsewhere (a Ray node) the error ends the sweep when it is collected
            os.kill(int(launcher), signal.SIGUSR1)
        raise


@hydra.main(config_path=str(CONF_DIR), config_name="evaluate", version_base="1.3")
def evaluate_app(cfg: DictConfig) -> dict:
    """Hydra entry point of ``evaluate``; prints the metrics JSON as the last stdout line."""
    from .evaluate import evaluate, print_metrics, succeeded

    try:
        metrics = evaluate(cfg, HydraConfig.get().runtime.output_dir)
    except ValueError as exc:  # a bad value the up-front validation could not see
        print(f"error: {exc}", file=sys.stderr, flush=True)
        raise SystemExit(2) from None
    except OSError as exc:
        print(f"error: {storage_message(exc, HydraConfig.get().runtime.output_dir)}", file=sys.stderr, flush=True)
        raise SystemExit(1) from None
    print_metrics(metrics)
    if not succeeded(metrics):
        print(f"error: the run did not finish: status {metrics.get('status')!r}, SSE {metrics.get('sse')}",
              file=sys.stderr, flush=True)
        raise SystemExit(1)
    return metrics


def _passthrough(app, command: str, args: list[str]) -> int:
    sys.argv = [f"python -m pipeline {command}", *args]
    try:
        app()
    except SystemExit as exc:
        return exc.code if isinstance(exc.code, int) else (0 if exc.code is None else 1)
    return 0


def _run_app(app, command: str, args: list[str]) -> None:
    """One launch of the Hydra app; its errors raised, not printed (HYDRA_FULL_ERROR)."""
    sys.argv = [f"python -m pipeline {command}", *args]
    try:
        app()
    except SystemExit as exc:
        if exc.code not in (0, None):
            raise RuntimeError(f"the launcher exited with status {exc.code}") from None


def _worker_died(exc: BaseException) -> bool:
    names = {type(e).__name__ for e in (exc, exc.__cause__, exc.__context__) if e is not None}
    return bool(names & {"TerminatedWorkerError", "BrokenProcessPool", "WorkerInterrupt"})


def _launch(app, command: str, args: list[str]) -> int:
    if any(a in ("--help", "-h", "--hydra-help", "--info", "--cfg", "-c", "--resolve", "--package", "-p",
                 "--shell-completion", "-sc") for a in args):
        return _passthrough(app, command, args)
    if command == "run":
        # before the plan: a sweep's workers start during it (pipeline/launch.py), and inherit this
        os.environ["HYDRA_FULL_ERROR"] = "1"  # errors reach the code below instead of being printed
        os.environ[LAUNCHER_PID_ENV] = str(os.getpid())
        os.environ[LAUNCHER_HOST_ENV] = socket.gethostname()
    try:
        p = sweep.plan(command, args, on_launcher=start_workers if command == "run" else None)
    except sweep.PlanError as exc:
        stop_workers()
        print(f"error: {exc}", file=sys.stderr)
        return 2
    if command == "evaluate":
        return _passthrough(app, command, args)
    try:
        return _launch_planned(app, command, args, p)
    finally:
        stop_workers()  # workers the launch did not take: it ended early, or had no job to run


def _launch_planned(app, command: str, args: list[str], p: sweep.Plan) -> int:
    started, since = time.perf_counter(), time.time()
    with contextlib.ExitStack() as stack:
        try:
            for root in sorted({job.job_dir.parent for job in p.jobs} | {p.root}):
                stack.enter_context(FolderLock(root, "sweep", wait=p.lock_wait))
            p = sweep.inspect(p)  # another sweep may have finished jobs while we waited
        except FolderBusy as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 1
        except sweep.PlanError as exc:
            print(f"error: {exc}", file=sys.stderr)
            return 2
        except OSError as exc:
            print(f"error: {storage_message(exc, p.root)}", file=sys.stderr)
            return 1
        if p.multirun:
            compile_kernels(p)  # first: an early worker may do it meanwhile
            clean_stale(p, up_to_date_only=True)
            if p.skipped < len(p.jobs):
                launch_takes_workers()
        status = _launch_rounds(app, command, args, p)
    if status is not None:
        return status
    summary, status = sweep.summarise(p, time.perf_counter() - started, since)
    print(summary, file=sys.stderr if status else sys.stdout, flush=True)
    return status


def _launch_rounds(app, command: str, args: list[str], p: sweep.Plan) -> int | None:
    """Launch the sweep, again on its unfinished jobs when a worker process died (up to
    ``runner.retries`` times). Returns an exit status to end with, or None for the summary."""
    previous = signal.signal(signal.SIGUSR1, _stop_on_signal)
    try:
        for launch in range(1, p.retries + 2):
            if p.multirun:
                pending = len(p.jobs) - p.skipped
                print(f"pipeline {command}: {len(p.jobs)} jobs in {p.root} "
                      f"({p.skipped} up to date, skipped; {pending} to run)", flush=True)
                os.environ[sweep.PLAN_ENV] = str(sweep.write_plan(p))
                sweep.write_manifest(p, args)
            monitor = ProgressMonitor(p) if p.multirun else contextlib.nullcontext()
            try:
                with monitor, planned_sweep(p):
                    _run_app(app, command, args)
                return None
            except SweepStop as exc:
                _ignore_stop_requests()  # a second job's on the same full disk: already stopping
                clean_stale(p, up_to_date_only=False, wait=STOPPED_JOBS_WAIT_S)
                why = getattr(monitor, "stop_reason", None) or str(exc)
                print(f"error: sweep stopped: {why}; finished jobs are kept: free space or fix the "
                      f"folder, then rerun the same command to resume", file=sys.stderr, flush=True)
                return 1
            except KeyboardInterrupt:
                _ignore_stop_requests()
                clean_stale(p, up_to_date_only=False, wait=STOPPED_JOBS_WAIT_S)
                done = sum(_done(job) for job in p.jobs)
                print(f"\ninterrupted: {done} of {len(p.jobs)} jobs are finished and kept; rerun the "
                      f"same command to resume", file=sys.stderr, flush=True)
                return 130
            except Exception as exc:  # noqa: BLE001 - sorted into messages below
                if is_storage_error(exc):
                    print(f"error: {storage_message(exc, p.root)}", file=sys.stderr, flush=True)
                    return 1
                if _worker_died(exc) and launch <= p.retries:
                    p = sweep.inspect(p)
                    print(f"warning: a worker process died ({type(exc).__name__}: {str(exc).splitlines()[0]}); "
                          f"launching again on the {len(p.jobs) - p.skipped} unfinished jobs "
                          f"({launch} of {p.retries} relaunches)", file=sys.stderr, flush=True)
                    continue
                if _worker_died(exc):
                    print(f"error: a worker process died again ({type(exc).__name__}); giving up after "
                          f"{p.retries} relaunches", file=sys.stderr, flush=True)
                    return None
                log.debug("sweep failed", exc_info=exc)
                print(f"error: the sweep failed: {type(exc).__name__}: {exc}", file=sys.stderr, flush=True)
                return None
        return None
    finally:
        # the launch is over: a stop request that comes now (a job still ending on the full disk
        # that stopped the sweep) has nothing left to stop, and SIGUSR1's default action would
        # end this process before its summary
        signal.signal(signal.SIGUSR1, signal.SIG_IGN if previous == signal.SIG_DFL else previous)


def _ignore_stop_requests() -> None:
    signal.signal(signal.SIGUSR1, signal.SIG_IGN)


def _done(job: sweep.PlannedJob) -> bool:
    from .results import load_result

    result = load_result(job.job_dir / "result.json")
    return result is not None and result.get("config_hash") == job.config_hash


def _parser(command: str, description: str):
    import argparse

    return argparse.ArgumentParser(prog=f"{_prog()} {command}", description=description)


def _parse(parser, rest: list[str]):
    """The parsed options, or the exit status of ``--help`` (0) or of a usage error (2)."""
    try:
        return parser.parse_intermixed_args(rest)
    except SystemExit as exc:  # a status, not an exception
        return int(exc.code or 0)


def _aggregate(command: str, rest: list[str]) -> int:
    """``tables``, ``figures`` and ``report``."""
    if command == "tables":
        parser = _parser("tables", "Collect the job folders' results into outputs/tables/: results.{parquet,csv} "
                                   "(one row per job), failed_jobs.csv, and the paper's Tables II and III "
                                   "(table2/table3.{csv,md,tex}; disturbance.* when several loads ran).")
        parser.add_argument("dirs", nargs="+", metavar="DIR", help="sweep or job folders, e.g. outputs/table2")
        parser.add_argument("--out", default="outputs/tables", metavar="DIR",
                            help="output folder (default: %(default)s)")
        parser.add_argument("--metrics", default=None, metavar="FILE.json",
                            help="also write the summary metrics as JSON there (for DVC)")
        ns = _parse(parser, rest)
        if isinstance(ns, int):
            return ns
        from . import tables

        return tables.main([Path(d) for d in ns.dirs], ns.out, ns.metrics)
    if command == "figures":
        parser = _parser("figures", "Draw the figures of the job folders' results into outputs/figures/: "
                                    "Figures 2-4 analogues (position_i<P>_t<T>.png), convergence_i<P>_t<T>.png, "
                                    "heatmap_sse.png, disturbance_sse.png.")
        parser.add_argument("dirs", nargs="+", metavar="DIR", help="sweep or job folders, e.g. outputs/table2")
        parser.add_argument("--out", default="outputs/figures", metavar="DIR",
                            help="output folder (default: %(default)s)")
        ns = _parse(parser, rest)
        if isinstance(ns, int):
            return ns
        from . import figures

        return figures.main([Path(d) for d in ns.dirs], ns.out)
    if command == "report":
        parser = _parser("report", "Test the paper's claims over seeds under each set of assumptions; writes "
                                   "report.md, claims.csv, comparisons.csv, claims_matrix.csv, stress.csv, ...")
        parser.add_argument("dirs", nargs="+", type=Path, metavar="DIR",
                            help="paper-literal job folders (the grid and disturbance sweeps)")
        parser.add_argument("--fair", nargs="+", type=Path, default=[], metavar="DIR",
                            help="fair-comparison job folders: the 'fair' and 'fair, held-out' sets")
        parser.add_argument("--robustness", nargs="+", type=Path, default=[], metavar="DIR",
                            help="robustness job folders: the 'robust' set and the robustness section")
        parser.add_argument("--baselines", nargs="+", type=Path, default=[], metavar="DIR",
                            help="baselines job folders (experiment=baselines): all six optimisers ranked")
        parser.add_argument("--out", type=Path, default=Path("outputs/report"), metavar="DIR",
                            help="output folder (default: %(default)s)")
        try:
            ns = parser.parse_args(rest)
        except SystemExit as exc:  # --help (0) or a usage error (2): a status, not an exception
            return int(exc.code or 0)
        from . import report

        return report.main(ns.dirs, ns.out, fair=ns.fair, robustness=ns.robustness, baselines=ns.baselines)
    raise AssertionError(command)


# -- tab completion ----------------------------------------------------------------------
# Hydra's own bash script cannot serve `python -m pipeline run`: it registers the completion
# for the program name it reads from sys.argv[0] ("python -m pipeline run" here, which
# `complete` refuses: "-m: invalid option"), its function only knows `python script.py` and
# `app`, and it asks `app -sc query=bash` without our subcommand. So `run -sc install=bash`
# prints the script below, which recognises `python -m pipeline <command>` and
# `eha-tune <command>`, completes the commands and their options itself and asks Hydra
# (`<command> -sc query=bash`) for the keys, groups and values of run and evaluate, with
# COMP_LINE rewritten to the form Hydra's parser expects (`app KEY=VALUE ...`).
_BASH_SCRIPT = r"""# tab completion of `python -m pipeline` and `eha-tune` (keys and groups from Hydra)
if [[ "$(complete -p python 2>/dev/null)" != *_eha_tune_completion* ]]; then
    export _EHA_TUNE_OLD_COMP="$(complete -p python 2>/dev/null)"
fi
_eha_tune_completion()
{
    local line=${COMP_LINE:0:$COMP_POINT}
    local words first=1 prog
    read -ra words <<< "$line"  # split on blanks, no pathname expansion
    prog=("${words[0]}")
    if [[ "${words[0]##*/}" == python* ]]; then
        if [[ "${words[1]}" != "-m" || "${words[2]}" != "pipeline" ]]; then
            return 0  # another python command: files (complete -o default)
        fi
        first=3
        prog=("${words[0]}" -m pipeline)
    fi
    local cword=${#words[@]} cur=""
    if [[ "$line" != *" " ]]; then
        cword=$((cword - 1))
        cur=${words[$cword]}
    fi
    local choices=""
    if (( cword < first )); then
        return 0
    elif (( cword == first )); then
        choices="run evaluate tables figures report record --help"
    else
        case "${words[$first]}" in
            run|evaluate)
                if [[ "$cur" == -* ]]; then
                    choices="-m --multirun -v --verbose --help --cfg --info"
                else
                    choices=$(COMP_POINT=$COMP_POINT COMP_LINE="$line" "${prog[@]}" "${words[$first]}" -sc query=bash 2>/dev/null)
                fi ;;
            tables) [[ "$cur" == -* ]] && choices="--out --metrics --help" ;;
            figures) [[ "$cur" == -* ]] && choices="--out --help" ;;
            report) [[ "$cur" == -* ]] && choices="--fair --robustness --out --help" ;;
            record) [[ "$cur" == -* ]] && choices="--out --help" ;;
        esac
    fi
    [[ -n "$choices" ]] && COMPREPLY=($(compgen -W "$choices" -- "$cur"))
    return 0
}
COMP_WORDBREAKS=${COMP_WORDBREAKS//=}
complete -o nospace -o default -F _eha_tune_completion eha-tune python python3 %(python)s
"""

_BASH_UNINSTALL = r"""complete -r eha-tune python python3 %(python)s 2>/dev/null
if [ -n "$_EHA_TUNE_OLD_COMP" ]; then eval "$_EHA_TUNE_OLD_COMP"; fi
unset -f _eha_tune_completion
unset _EHA_TUNE_OLD_COMP
"""


def _completion_request(args: list[str]) -> str | None:
    """The value of ``-sc``/``--shell-completion`` (``install=bash``, ``query=bash``, ...)."""
    for i, arg in enumerate(args):
        if arg in ("-sc", "--shell-completion"):
            return args[i + 1] if i + 1 < len(args) else ""
        if arg.startswith("--shell-completion="):
            return arg.split("=", 1)[1]
    return None


def _hydra_comp_line(line: str) -> str:
    """``python -m pipeline run -m -v algo=ps`` -> ``pipeline -m algo=ps``: the program and the
    command words dropped (Hydra's parser strips one program word), and our own -v."""
    words = line.split()
    first = 3 if words[:1] and Path(words[0]).name.startswith("python") and words[1:3] == ["-m", "pipeline"] else 1
    rest = [w for w in words[first + 1:] if w not in ("-v", "--verbose")]
    tail = " " if not line or line.endswith(" ") else ""
    return " ".join(["pipeline", *rest]) + tail


def _complete(app, command: str, request: str) -> int:
    """``-sc install=bash`` / ``uninstall=bash`` (our script) and ``-sc query=bash`` (Hydra)."""
    action, _, shell = request.partition("=")
    if shell != "bash" or action not in ("install", "uninstall", "query"):
        print(f"error: shell completion is for bash: -sc install=bash, -sc uninstall=bash "
              f"(got {request!r})", file=sys.stderr)
        return 2
    python = Path(sys.executable).name
    if action == "install":
        print(_BASH_SCRIPT % {"python": python if python not in ("python", "python3") else ""})
        return 0
    if action == "uninstall":
        print(_BASH_UNINSTALL % {"python": python if python not in ("python", "python3") else ""})
        return 0
    import io

    os.environ["COMP_LINE"] = _hydra_comp_line(os.environ.get("COMP_LINE", ""))
    os.environ["COMP_POINT"] = str(len(os.environ["COMP_LINE"]))
    buffer = io.StringIO()
    with contextlib.redirect_stdout(buffer):
        status = _passthrough(app, command, ["-sc", "query=bash"])
    # the schemas' group is no choice to offer
    print(" ".join(w for w in buffer.getvalue().split() if not w.startswith(("schema=", "schema/"))))
    return status


def _verbose(rest: list[str]) -> list[str]:
    """``-v``/``--verbose`` turned into the overrides that show the INFO lines on the console.

    ``-m`` moves to the front: Hydra's parser takes the overrides as one run of words, so
    ``seed=0,1 -m`` followed by the added overrides would be refused."""
    if not any(a in ("-v", "--verbose") for a in rest):
        return rest
    multirun = [a for a in rest if a in ("-m", "--multirun")]
    others = [a for a in rest if a not in ("-v", "--verbose", "-m", "--multirun")]
    return [*multirun, *others, *VERBOSE_OVERRIDES]


def main(argv: list[str] | None = None) -> int:
    """Dispatch on the first word; returns the process exit status."""
    args = list(sys.argv[1:] if argv is None else argv)
    usage = USAGE.format(prog=_prog())
    if not args or args[0] in ("-h", "--help", "help"):
        print(usage, file=sys.stdout if args else sys.stderr)
        return 0 if args else 2
    command, rest = args[0], args[1:]
    if command in ("tables", "figures", "report"):
        try:
            return _aggregate(command, rest)
        except OSError as exc:  # an output folder that is read-only or full
            print(f"error: {command}: {storage_message(exc, '.')}", file=sys.stderr)
            return 1
        except KeyboardInterrupt:
            print(f"\ninterrupted: {command} wrote nothing half-done (every file is replaced whole)",
                  file=sys.stderr)
            return 130
    if command == "record":
        from . import record

        return record.main(rest, prog=f"{_prog()} record")
    if command in ("run", "evaluate"):
        app = run_app if command == "run" else evaluate_app
        request = _completion_request(rest)
        if request is not None:
            return _complete(app, command, request)
        return _launch(app, command, _verbose(rest))
    print(f"error: unknown command {command!r}; valid commands: {', '.join(COMMANDS)}\n\n{usage}",
          file=sys.stderr)
    return 2


def _main_interruptible() -> int:
    signal.signal(signal.SIGINT, signal.default_int_handler)
    try:
        return main()
    except KeyboardInterrupt:  # before a sweep started (planning) or between its phases
        print("\ninterrupted; finished jobs are kept, rerun the same command to resume",
              file=sys.stderr, flush=True)
        return 130


if __name__ == "__main__":
    status = _main_interruptible()
    # The work is done and its files are closed: the interpreter's last full collection of a
    # heap of numba's, LLVM's, Hydra's and pandas' objects would only delay the exit (0.5-0.6 s).
    gc.freeze()
    sys.exit(status)
