"""Where a fit program's compiled code comes from: XLA's fused instructions attributed to fitkit's source.

    python benchmarks/hlo_sources.py lambert+poly4                 # the free phase, cosine loss, 384 × 3 samples
    python benchmarks/hlo_sources.py lambert+ggx:fresnel --loss cbrt --samples 1536 --phase diagnostics
    python benchmarks/hlo_sources.py lambert+blinn --top 20

Lowers and compiles one fit program (``--phase free``, ``strict`` or ``diagnostics``, as ``fitkit.fit`` builds
it) with XLA's dump on (``--xla_dump_to``, a temporary folder, removed at the end unless ``--keep``), then reads the optimized HLO module: every
fusion's size (the instructions of the computation it calls) is charged to the Python frames on its stack
(the module's own ``StackFrames`` table). It prints the compile and trace times, the fusion and while-loop
counts, the functions by inclusive share of the fused instructions (a function appears once per fusion
whatever its depth) and the innermost source lines.

XLA's compile time grows with the code it generates, and a fit program is compiled per spec, loss, option set
and sample bucket; a loop body unrolled into the program, or one evaluated at two call sites, shows here as a
function with a large share. The 10 % quantile of the data-driven start, unrolled, was 10.5 % of a
``lambert+poly4`` free program this way (docs/fitting.md, the suite section). Not a timed test: a
measurement for deciding what to make cheaper. The share of fused instructions is a proxy for compile time,
not a measure of it: confirm a change by compiling before and after.
"""

from __future__ import annotations

import argparse
import collections
import functools
import os
import pathlib
import re
import shutil
import tempfile
import time


def _tables(lines):
    """(file locations, stack frames) of an HLO module's text: location id → (file, function, line), frame id →
    (location id, parent frame id)."""
    files, funcs, locs, frames = {}, {}, {}, {}
    section = None
    for line in lines:
        s = line.strip()
        if s in ("FileNames", "FunctionNames", "FileLocations", "StackFrames"):
            section = s
            continue
        if not s:
            continue
        if section in ("FileNames", "FunctionNames"):
            m = re.match(r'(\d+) "(.*)"$', s)
            if not m:
                section = None
                continue
            (files if section == "FileNames" else funcs)[int(m[1])] = m[2]
        elif section == "FileLocations":
            m = re.match(r"(\d+) \{file_name_id=(\d+) function_name_id=(\d+) line=(\d+)", s)
            if not m:
                section = None
                continue
            locs[int(m[1])] = (files[int(m[2])], funcs[int(m[3])], int(m[4]))
        elif section == "StackFrames":
            m = re.match(r"(\d+) \{file_location_id=(\d+) parent_frame_id=(\d+)", s)
            if not m:
                section = None
                continue
            frames[int(m[1])] = (int(m[2]), int(m[3]))
    return locs, frames


def attribute(text: str):
    """(fused instructions in all, Counter by "file:function" inclusive, Counter by "file:function:line" innermost,
    fusion count, while-loop count) of an optimized HLO module's text."""
    lines = text.splitlines()
    locs, frames = _tables(lines)
    sizes, current = {}, None
    for line in lines:
        m = re.match(r"^(?:ENTRY )?%(\S+) .*\{$", line)
        if m:
            current = m[1]
            sizes[current] = 0
        elif line.startswith("}"):
            current = None
        elif current and " = " in line:
            sizes[current] += 1

    def stack(frame):
        out, seen = [], set()
        while frame in frames and frame not in seen:
            seen.add(frame)
            loc, parent = frames[frame]
            out.append(locs[loc])
            if parent == frame:
                break
            frame = parent
        return out

    inclusive, innermost = collections.Counter(), collections.Counter()
    total = fusions = 0
    for line in lines:
        if " fusion(" not in line:
            continue
        fusions += 1
        called = re.search(r"calls=%([^,\s]+)", line)
        size = sizes.get(called[1], 1) if called else 1
        frame = re.search(r"stack_frame_id=(\d+)", line)
        if not frame:
            continue
        frames_of = [f for f in stack(int(frame[1])) if "/fitkit/" in f[0]]
        if not frames_of:
            continue
        total += size
        for key in {f"{pathlib.Path(f[0]).name}:{f[1]}" for f in frames_of}:
            inclusive[key] += size
        f = frames_of[0]
        innermost[f"{pathlib.Path(f[0]).name}:{f[1]}:{f[2]}"] += size
    whiles = sum(1 for line in lines if re.search(r"\swhile\(", line))
    return total, inclusive, innermost, fusions, whiles


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("spec")
    ap.add_argument("--loss", default="cosine")
    ap.add_argument("--samples", type=int, default=384, help="the sample bucket (rows)")
    ap.add_argument("--channels", type=int, default=3)
    ap.add_argument("--phase", choices=("free", "strict", "diagnostics"), default="free")
    ap.add_argument("--top", type=int, default=30)
    ap.add_argument("--keep", action="store_true", help="keep XLA's dump folder (removed otherwise)")
    args = ap.parse_args(argv)

    dump = tempfile.mkdtemp(prefix="fitkit-hlo-")
    from fitkit._xla import use_fast_compile

    use_fast_compile()  # the option the command line and the suite run with
    os.environ["XLA_FLAGS"] += (f" --xla_dump_to={dump} --xla_dump_hlo_as_text"
                                " --xla_dump_hlo_module_re=.*fit_(free|strict|diagnostics)_core.*")
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", True)
    from fitkit._fit._core import diagnostic_options, fit_diagnostics_core, fit_free_core, fit_strict_core
    from fitkit._fit._fit import free_options
    from fitkit._fit._options import fit_options
    from fitkit._spec import parse_spec

    spec = parse_spec(args.spec)
    opts = fit_options("hlo_sources", None, {"loss": args.loss})
    n, C = args.samples, args.channels
    f64 = jnp.float64
    arrays = [jax.ShapeDtypeStruct((n, 3), f64)] * 2 + [jax.ShapeDtypeStruct((n, C), f64),
                                                         jax.ShapeDtypeStruct((n,), f64)]
    P = spec.n_shape + len(spec.terms) * C  # the common parameter layout (shapes, then raw scales)
    raw = jax.ShapeDtypeStruct((P,), f64)
    scalar = jax.ShapeDtypeStruct((), f64)
    if args.phase == "free":
        fn, extra = functools.partial(fit_free_core, spec, free_options(opts)), []
    elif args.phase == "strict":
        fn, extra = functools.partial(fit_strict_core, spec, opts), [raw]
    else:
        fn = functools.partial(fit_diagnostics_core, spec, diagnostic_options(opts))
        extra = [raw, scalar, jax.ShapeDtypeStruct((), jnp.int32), jax.ShapeDtypeStruct((), jnp.int32), scalar]
    t0 = time.perf_counter()
    lowered = jax.jit(fn).lower(*arrays, *extra)
    t1 = time.perf_counter()
    lowered.compile()
    t2 = time.perf_counter()
    (path,) = sorted(pathlib.Path(dump).glob("*cpu_after_optimizations.txt"))
    total, inclusive, innermost, fusions, whiles = attribute(path.read_text())
    kept = f" (XLA's dump in {dump})" if args.keep else ""
    if not args.keep:
        shutil.rmtree(dump, ignore_errors=True)
    print(f"{args.spec}, {args.phase} phase, loss {args.loss!r}, {n} × {C} samples: trace + lower {t1 - t0:.2f} s, "
          f"compile {t2 - t1:.2f} s; {fusions} fusions, {whiles} while loops, {total} fused instructions "
          f"charged to fitkit's source{kept}")
    print("\nby function (inclusive):")
    for key, size in inclusive.most_common(args.top):
        print(f"  {size:7d}  {100 * size / max(total, 1):5.1f} %  {key}")
    print("\nby source line (innermost fitkit frame):")
    for key, size in innermost.most_common(args.top):
        print(f"  {size:7d}  {100 * size / max(total, 1):5.1f} %  {key}")


if __name__ == "__main__":
    main()
