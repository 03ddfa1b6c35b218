"""``fitkit`` entry point: global options, subcommand registry, one-line errors and exit codes.

Exit codes: 0 success; 1 usage or input error (bad file, bad spec, unwritable output); 2 a fit did not
converge or violated a constraint; 130 interrupted (Ctrl-C; no half-written file is left, every writer
writes to a temporary file and renames).
"""

from __future__ import annotations

import argparse
import sys
import traceback
import warnings

from . import _commands
from ._output import FitFailed, Output

EXIT_OK, EXIT_INPUT, EXIT_FIT, EXIT_INTERRUPT = 0, 1, 2, 130


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit code 1 (argparse's default is 2, our fit-failure code)
        self.print_usage(sys.stderr)
        print(f"fitkit: error: {message}", file=sys.stderr)
        raise SystemExit(EXIT_INPUT)


def _version() -> str:
    """The installed version, read from the package metadata (no import of fitkit or JAX)."""
    import importlib.metadata

    try:
        return importlib.metadata.version("fitkit")
    except importlib.metadata.PackageNotFoundError:  # pragma: no cover - running from a source tree
        return "0.0.0+unknown"


def _global_options(parser, default):
    """--json, -q, -v: accepted before or after the command (the command's copy does not reset them)."""
    parser.add_argument("--json", action="store_true", default=default, help="machine-readable result on stdout")
    parser.add_argument("-q", "--quiet", action="store_true", default=default, help="no human-readable output")
    parser.add_argument("-v", "--verbose", action="store_true", default=default,
                        help="more output; tracebacks on errors")


def build_parser() -> argparse.ArgumentParser:
    top = argparse.ArgumentParser(add_help=False)
    _global_options(top, False)
    common = argparse.ArgumentParser(add_help=False)
    _global_options(common, argparse.SUPPRESS)
    parser = _Parser(
        prog="fitkit",
        description="Fit normalized, energy-conserving reflectance lobes to gonioreflectometer data "
                    "and export them to engines.",
        epilog="Exit codes: 0 ok, 1 usage or input error, 2 fit did not converge or violated a constraint. "
               "Run 'fitkit COMMAND --help' for examples.",
        parents=[top],
    )
    parser.add_argument("--version", action="version", version=f"fitkit {_version()}")
    sub = parser.add_subparsers(dest="command", metavar="COMMAND", parser_class=_Parser)
    for name, (summary, example, add_arguments, _run) in _commands.COMMANDS.items():
        p = sub.add_parser(name, help=summary, description=summary, parents=[common],
                           epilog=f"Example:\n  {example}", formatter_class=argparse.RawDescriptionHelpFormatter)
        add_arguments(p)
    return parser


def _timings(path):
    """With FITKIT_TIMINGS=PATH: sum JAX's own compile events and write them with the command's wall time
    as JSON at exit (``benchmarks/bench_latency.py`` reads it; docs/fitting.md)."""
    import atexit
    import json
    import time

    start = time.perf_counter()
    totals = {"jax_import": 0.0, "trace": 0.0, "lower": 0.0, "compile": 0.0, "cache_read": 0.0}
    names = {"/jax/core/compile/jaxpr_trace_duration": "trace",
             "/jax/core/compile/jaxpr_to_mlir_module_duration": "lower",
             "/jax/core/compile/backend_compile_duration": "compile",
             "/jax/compilation_cache/cache_retrieval_time_sec": "cache_read"}

    def listen():
        t0 = time.perf_counter()
        import jax

        totals["jax_import"] += time.perf_counter() - t0

        def on_event(event, duration, **_):
            if event in names:
                totals[names[event]] += duration

        jax.monitoring.register_event_duration_secs_listener(on_event)

    def write():
        totals["main"] = time.perf_counter() - start
        with open(path, "w", encoding="utf-8") as f:
            json.dump(totals, f)

    atexit.register(write)
    return listen


def _from_interrupt(err: BaseException) -> bool:
    """True when ``err`` was raised while handling, or directly from, a KeyboardInterrupt."""
    seen = set()
    while err is not None and id(err) not in seen:
        if isinstance(err, KeyboardInterrupt):
            return True
        seen.add(id(err))
        err = err.__cause__ or err.__context__
    return False


class _Interrupts:
    """Python's Ctrl-C (KeyboardInterrupt), remembered.

    An interrupt raised while a garbage-collector callback runs (JAX registers one) is printed as "Exception
    ignored" and dropped by Python, and the command would go on to replace its outputs. While a command runs,
    SIGINT sets ``fitkit._atomic.INTERRUPTED`` (no output is committed after it) and is remembered here (the
    command exits 130 even where the KeyboardInterrupt itself was lost). Installed only where SIGINT has Python's
    default handler: a process that ignores SIGINT (a pytest-xdist worker, ``nohup``) keeps ignoring it.
    """

    def __init__(self):
        self.seen = False
        self._previous = None

    def _handler(self, signum, frame):
        self.seen = True
        atomic = sys.modules.get("fitkit._atomic")  # loaded by the door checks or with fitkit: not imported here
        if atomic is not None:
            atomic.INTERRUPTED.set()
        raise KeyboardInterrupt

    def __enter__(self):
        import signal
        import threading

        if threading.current_thread() is threading.main_thread() and \
                signal.getsignal(signal.SIGINT) is signal.default_int_handler:
            self._previous = signal.signal(signal.SIGINT, self._handler)
        return self

    def __exit__(self, *exc):
        import signal

        if self._previous is not None:
            signal.signal(signal.SIGINT, self._previous)
        atomic = sys.modules.get("fitkit._atomic")
        if atomic is not None:
            atomic.INTERRUPTED.clear()
        return False


def main(argv=None) -> int:
    import os

    listen = _timings(os.environ["FITKIT_TIMINGS"]) if os.environ.get("FITKIT_TIMINGS") else None
    parser = build_parser()
    args = parser.parse_args(argv)
    if args.command is None:
        parser.print_help(sys.stderr)
        return EXIT_INPUT
    out = Output(json_mode=args.json, quiet=args.quiet, verbose=args.verbose)
    run = _commands.COMMANDS[args.command][3]
    interrupts = _Interrupts()
    try:
        try:
            with interrupts, warnings.catch_warnings():
                check = _commands.CHECKS.get(args.command)
                if check is not None:  # the untrusted input and the outputs, before JAX is loaded
                    check(args)
                if args.command not in _commands.NO_JAX:  # importing JAX takes ~1.5 s: Ctrl-C lands here often
                    if listen is not None:
                        listen()
                    _commands.configure_jax()
                # a warning is one line on stderr, named like the errors (not Python's two-line file:line form),
                # each time it happens
                warnings.simplefilter("always", UserWarning)
                warnings.showwarning = lambda message, *_, **__: print(f"fitkit {args.command}: warning: {message}",
                                                                        file=sys.stderr)
                code = run(args, out) or EXIT_OK
                if interrupts.seen:  # Python dropped the KeyboardInterrupt; nothing was committed after it
                    raise KeyboardInterrupt
                return code
        except Exception as err:
            # Ctrl-C inside an import or a C extension's initialisation surfaces as another exception raised
            # from the KeyboardInterrupt (matplotlib's Agg backend: "ImportError: initialization failed")
            if _from_interrupt(err):
                raise KeyboardInterrupt from err
            raise
    except FitFailed as err:
        print(f"fitkit {args.command}: {err}", file=sys.stderr)
        return EXIT_FIT
    except KeyboardInterrupt:
        print(f"fitkit {args.command}: interrupted", file=sys.stderr)
        return EXIT_INTERRUPT
    except (ValueError, TypeError, OSError, KeyError) as err:
        if args.verbose:
            traceback.print_exc()
        msg = str(err).splitlines()[0] if str(err) else type(err).__name__
        if isinstance(err, OSError) and err.filename and str(err.filename) not in msg:
            msg = f"{err.filename}: {msg}"
        print(f"fitkit {args.command}: error: {msg}", file=sys.stderr)
        return EXIT_INPUT


if __name__ == "__main__":  # pragma: no cover
    sys.exit(main())
