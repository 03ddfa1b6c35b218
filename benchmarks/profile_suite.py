"""Where the test suite's time goes: compilation, tracing, lowering and the rest, per test file and per program.

    python benchmarks/profile_suite.py                       # the whole suite, as the README runs it
    python benchmarks/profile_suite.py tests/test_select.py  # any pytest arguments
    python benchmarks/profile_suite.py --all-programs        # every distinct fit program, grouped by spec

Runs pytest (the project's addopts: two xdist workers) with this file as a plugin in every worker. The plugin
records JAX's own monitoring events per test (``/jax/core/compile/backend_compile_duration``,
``jaxpr_trace_duration``, ``jaxpr_to_mlir_module_duration``, compilation-cache reads) and every fit program a
worker builds (``fitkit._fit._programs.Program``: name, spec, options, argument shapes, its compile time), then
prints worker seconds per file split into those parts, the distinct fit programs by compile time, the jitted
functions (every jit, by the name JAX reports) that cost most, and which programs were built by both workers.
"rest" is everything else: execution, subprocesses (whose compilation the parent cannot see), I/O. Not a
timed test: a measurement for deciding what to make cheaper.
"""

from __future__ import annotations

import collections
import json
import os
import pathlib
import subprocess
import sys
import tempfile
import time

ROOT = pathlib.Path(__file__).resolve().parents[1]
_OUT = "FITKIT_PROFILE_SUITE_DIR"
_PARTS = ("backend_compile_duration", "jaxpr_trace_duration", "jaxpr_to_mlir_module_duration",
          "cache_retrieval_time_sec")

# -- the plugin (loaded by pytest in each worker with -p profile_suite) --------------------------------------

if os.environ.get(_OUT) and "pytest" in sys.modules:
    import jax
    import pytest

    _events = collections.Counter()
    _rows: list = []
    _built: list = []
    _current = {"test": None}

    _by_function = collections.defaultdict(lambda: [0, 0.0])

    def _listen(event, duration, **kwargs):
        part = event.rsplit("/", 1)[-1]
        _events[part] += duration
        if part in _PARTS[:3]:  # per jitted function: how often it was traced, lowered, compiled, and for how long
            row = _by_function[(part, str(kwargs.get("fun_name", "?")))]
            row[0] += 1
            row[1] += duration

    jax.monitoring.register_event_duration_secs_listener(_listen)

    def _wrap_programs():
        from fitkit._fit import _programs

        call = _programs.Program.__call__

        def recorded(self, spec, opts, *arrays):
            key = self._key(spec, opts, arrays)
            if key in self._calls:
                return call(self, spec, opts, *arrays)
            before, start = _events["backend_compile_duration"], time.perf_counter()
            out = jax.block_until_ready(call(self, spec, opts, *arrays))
            _built.append({"test": _current["test"], "name": self.name, "spec": str(spec), "opts": repr(opts),
                              "shapes": repr(key[3]), "wall": time.perf_counter() - start,
                              "compile": _events["backend_compile_duration"] - before})
            return out

        _programs.Program.__call__ = recorded

    _wrap_programs()

    @pytest.hookimpl(hookwrapper=True)
    def pytest_runtest_protocol(item, nextitem):
        _current["test"] = item.nodeid
        before, start = dict(_events), time.perf_counter()
        yield
        _rows.append({"test": item.nodeid, "wall": time.perf_counter() - start,
                      **{k: _events[k] - before.get(k, 0.0) for k in _PARTS}})

    def pytest_unconfigure(config):
        worker = os.environ.get("PYTEST_XDIST_WORKER", "main")
        path = pathlib.Path(os.environ[_OUT]) / f"{worker}.json"
        functions = [[part, name, n, t] for (part, name), (n, t) in _by_function.items()]
        path.write_text(json.dumps({"tests": _rows, "programs": _built, "functions": functions}))


# -- the report ------------------------------------------------------------------------------------------------

def _changed(opts: str) -> str:
    """The fields of a FitOptions repr that differ from the defaults ("defaults" when none do)."""
    from fitkit import FitOptions

    default = set(repr(FitOptions()).removeprefix("FitOptions(").removesuffix(")").split(", "))
    own = opts.removeprefix("FitOptions(").removesuffix(")").split(", ")
    return ", ".join(f for f in own if f not in default) or "defaults"


def _report(folder: pathlib.Path, wall: float, all_programs: bool = False) -> None:
    workers = {p.stem: json.loads(p.read_text()) for p in sorted(folder.glob("*.json"))}
    tests = [t for w in workers.values() for t in w["tests"]]
    total = sum(t["wall"] for t in tests)
    parts = {k: sum(t[k] for t in tests) for k in _PARTS}
    rest = total - parts["backend_compile_duration"] - parts["jaxpr_trace_duration"] \
        - parts["jaxpr_to_mlir_module_duration"]
    print(f"wall {wall:.0f} s; worker seconds {total:.0f}: XLA compilation {parts['backend_compile_duration']:.0f}, "
          f"tracing {parts['jaxpr_trace_duration']:.0f}, lowering {parts['jaxpr_to_mlir_module_duration']:.0f}, "
          f"rest {rest:.0f} (cache reads {parts['cache_retrieval_time_sec']:.0f})")
    by_file = collections.defaultdict(lambda: collections.Counter())
    for t in tests:
        f = by_file[t["test"].split("::")[0]]
        f["wall"] += t["wall"]
        for k in _PARTS[:3]:
            f[k] += t[k]
    print(f"\n{'file':42s} {'worker s':>8s} {'compile':>8s} {'trace':>6s} {'lower':>6s} {'rest':>6s}")
    for name, f in sorted(by_file.items(), key=lambda kv: -kv[1]["wall"]):
        jit = sum(f[k] for k in _PARTS[:3])
        print(f"{name:42s} {f['wall']:8.1f} {f[_PARTS[0]]:8.1f} {f[_PARTS[1]]:6.1f} {f[_PARTS[2]]:6.1f} "
              f"{f['wall'] - jit:6.1f}")
    programs = [dict(p, worker=w) for w, doc in workers.items() for p in doc["programs"]]
    keys = collections.defaultdict(list)
    for p in programs:
        keys[(p["name"], p["spec"], p["opts"], p["shapes"])].append(p)
    compile_total = sum(p["compile"] for p in programs)
    print(f"\n{len(keys)} distinct fit programs, {compile_total:.0f} s of compilation "
          f"({compile_total / max(len(programs), 1):.1f} s each on average); the 15 costliest:")
    for p in sorted(programs, key=lambda p: -p["compile"])[:15]:
        shape = p["shapes"].split("),")[0].strip("(")
        print(f"  {p['compile']:5.1f} s  {p['name']:16s} {p['spec']:28s} {shape:14s} {p['test']}")
    if all_programs:  # which tests could share a program: the same spec under other shapes or options
        print("\nevery distinct fit program, by spec (compile s, program, shapes, options, first test):")
        for spec in sorted({k[1] for k in keys}):
            rows = [(k, v) for k, v in keys.items() if k[1] == spec]
            total = sum(p["compile"] for _, v in rows for p in v)
            print(f"  {spec}: {len(rows)} programs, {total:.1f} s")
            for k, v in sorted(rows, key=lambda kv: -sum(p["compile"] for p in kv[1])):
                shape = k[3].split("),")[0].strip("(")
                print(f"    {sum(p['compile'] for p in v):5.1f} s  {k[0]:16s} {shape:12s} {_changed(k[2]):28s} "
                      f"{v[0]['test']}")
    functions = collections.defaultdict(lambda: collections.Counter())
    for doc in workers.values():
        for part, name, n, t in doc.get("functions", []):
            functions[name][part] += t
            functions[name][part + " n"] += n
    print("\nthe jitted functions that cost most (all jits, fit programs included: worker seconds of tracing + "
          "lowering + compilation; times compiled):")
    for name, f in sorted(functions.items(), key=lambda kv: -sum(kv[1][k] for k in _PARTS[:3]))[:25]:
        print(f"  {sum(f[k] for k in _PARTS[:3]):6.1f} s  compile {f[_PARTS[0]]:6.1f} s × {f[_PARTS[0] + ' n']:<4d} "
              f"trace {f[_PARTS[1]]:5.1f} s  lower {f[_PARTS[2]]:5.1f} s  {name[:70]}")
    twice = [v for v in keys.values() if len(v) > 1]
    print(f"\nbuilt in more than one worker: {len(twice)} "
          f"(second builds {sum(min(q['compile'] for q in v) for v in twice):.1f} s of compilation)")


def main(argv=None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    all_programs = "--all-programs" in args
    args = [a for a in args if a != "--all-programs"]
    with tempfile.TemporaryDirectory(prefix="fitkit-profile-suite-") as tmp:
        env = dict(os.environ, **{_OUT: tmp})
        env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "benchmarks"), env.get("PYTHONPATH", "")]).rstrip(os.pathsep)
        start = time.perf_counter()
        proc = subprocess.run([sys.executable, "-m", "pytest", "-q", "-p", "profile_suite", *args], cwd=ROOT, env=env)
        _report(pathlib.Path(tmp), time.perf_counter() - start, all_programs)
    return proc.returncode


if __name__ == "__main__":
    sys.exit(main())
