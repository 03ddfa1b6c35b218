"""Cost of every cosⁿ substitute (issue 4): callgrind instructions, SASS count, JAX throughput, formula.

Not a test. Run from the repository root:

    python benchmarks/bench_lobe_cost.py            # writes docs/tables/lobe_cost.json

1. x86-64: each form's C function (``fitkit._approx._cost.c_function``) is compiled with
   ``gcc -O2`` into a driver that calls it (noinline) on N fixed u values in [0.96, 1] (inside every support); the same
   driver calling an empty function of the same signature is the baseline;
   ``valgrind --tool=callgrind`` counts instructions (deterministic); (form − empty)/N.
2. GPU: the same body as a ``__device__`` function inside a one-line kernel, compiled
   with ``nvcc -cubin -arch=sm_90`` (no GPU needed), SASS from ``cuobjdump -sass``; the
   count of non-NOP instructions minus the identity kernel's. Precise and
   ``-use_fast_math`` (where powf becomes ex2/lg2 on the SFU). cuobjdump is searched on
   PATH, then in $CUOBJDUMP (e.g. ``pip install --target DIR nvidia-cuda-cuobjdump
   nvidia-cuda-nvdisasm``; cuobjdump needs nvdisasm on PATH or in $NVDISASM_DIR).
3. JAX: evaluations per second of the fitkit lobe on a batch of (wi, wo) on this CPU,
   jitted, best of several runs, as a ratio to Blinn–Phong in the same process.
4. Arithmetic by formula (``fitkit._approx._cost.ARITHMETIC``).
"""

from __future__ import annotations

import json
import os
import pathlib
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np

ROOT = pathlib.Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from fitkit._approx._cost import ARITHMETIC, C_BODIES, PARAMS, POLY_DEGREES, c_function, flop_count  # noqa: E402
from fitkit.export._cost import per_call_instructions  # noqa: E402

N_CALLS = 20000

_DRIVER = r"""
#include <math.h>
__attribute__((noinline)) {func}
__attribute__((noinline)) float empty(float u, const float *p) {{ (void)p; return u; }}
static float us[{n}];
int main(void)
{{
    static const float p[] = {{ {params} }};
    unsigned s = 12345u;
    /* u in [0.96, 1]: inside every form's support (the highlight, the cost that matters) */
    for (int i = 0; i < {n}; ++i) {{ s = s * 1664525u + 1013904223u; us[i] = 0.96f + 0.04f * (float)(s >> 8) / 16777216.0f; }}
    volatile float sink = 0.0f;
    for (int i = 0; i < {n}; ++i) sink += EVAL(us[i], p);
    (void)sink;
    return 0;
}}
"""


def _run(cmd, **kw):
    return subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False, **kw)


def callgrind(form: str) -> float | None:
    """x86-64 instructions per call of the form beyond an empty noinline function (fitkit's one measurement)."""
    if shutil.which("gcc") is None or shutil.which("valgrind") is None:
        return None
    params = ", ".join(f"{v!r}f" for v in PARAMS[form])
    driver = _DRIVER.format(func=c_function(form), n=N_CALLS, params=params)
    return per_call_instructions(driver, ("lobe", "empty"), N_CALLS)


def _cuobjdump():
    for cand in (shutil.which("cuobjdump"), os.environ.get("CUOBJDUMP")):
        if cand and pathlib.Path(cand).is_file():
            return cand
    return None


def sass_counts(folder: pathlib.Path, fast: bool) -> dict | None:
    nvcc, dump = shutil.which("nvcc"), _cuobjdump()
    if nvcc is None or dump is None:
        return None
    kernels = ['extern "C" __global__ void k_identity(const float *u, const float *p, float *o)'
               " { int i = blockIdx.x * blockDim.x + threadIdx.x; o[i] = u[i]; }"]
    for form in C_BODIES:
        kernels.append(f"__device__ __forceinline__ {c_function(form, 'lobe_' + form)}".replace(
            "float lobe_", "float lobe_", 1))
        kernels.append(f'extern "C" __global__ void k_{form}(const float *u, const float *p, float *o)'
                       f" {{ int i = blockIdx.x * blockDim.x + threadIdx.x; o[i] = lobe_{form}(u[i], p); }}")
    cu = folder / ("lobes_fast.cu" if fast else "lobes.cu")
    cu.write_text("\n".join(kernels) + "\n")
    cubin = cu.with_suffix(".cubin")
    cmd = [nvcc, "-cubin", "-arch=sm_90", "-O3", str(cu), "-o", str(cubin)] + (["-use_fast_math"] if fast else [])
    proc = _run(cmd)
    if proc.returncode != 0:
        print("nvcc failed:", proc.stderr[-1500:], file=sys.stderr)
        return None
    env = dict(os.environ)
    env["PATH"] = str(pathlib.Path(dump).parent) + os.pathsep + os.environ.get("NVDISASM_DIR", "") + os.pathsep + env["PATH"]
    proc = _run([dump, "-sass", str(cubin)], env=env)
    if proc.returncode != 0:
        print("cuobjdump failed:", proc.stderr[-1500:], file=sys.stderr)
        return None
    counts, current = {}, None
    for line in proc.stdout.splitlines():
        m = re.search(r"Function : (\S+)", line)
        if m:
            current = m.group(1)
            counts[current] = 0
            continue
        m = re.match(r"\s*/\*[0-9a-f]{4}\*/\s+(.*?);", line)
        if m and current is not None:
            ins = m.group(1)
            if not re.search(r"\bNOP\b", ins) and not re.match(r"BRA\s+0x[0-9a-f]+\s*$", ins.split(") ")[-1]):
                counts[current] += 1
    base = counts.get("k_identity")
    return {form: counts[f"k_{form}"] - base for form in C_BODIES if f"k_{form}" in counts}


def jax_throughput(batch: int = 1 << 17, repeats: int = 7) -> dict:
    import jax
    import jax.numpy as jnp

    jax.config.update("jax_enable_x64", False)
    import fitkit

    rng = np.random.default_rng(0)

    def dirs():
        v = rng.normal(size=(batch, 3))
        v[:, 2] = np.abs(v[:, 2]) + 0.05
        return jnp.asarray(v / np.linalg.norm(v, axis=1, keepdims=True), jnp.float32)

    wi, wo = dirs(), dirs()
    lobes = {
        "blinn_powf": fitkit.BlinnPhong(jnp.float32(100.0)),
        "schlick": fitkit.Schlick(jnp.float32(100.0)),
        "lyon": fitkit.Lyon(jnp.float32(100.0)),
        "seed_quadratic": fitkit.CosQuadratic(*map(jnp.float32, (1.2, -0.5, 0.1))),
        "seed_cubic": fitkit.CosCubic(*map(jnp.float32, (0.4, 1.2, -0.5, 0.1))),
        **{f"poly{k}": fitkit.PolyLobe(jnp.asarray(PARAMS[f"poly{k}"][2:-1], jnp.float32), jnp.float32(0.96))
           for k in POLY_DEGREES},
    }
    rates = {}
    for form, lobe in lobes.items():
        f = jax.jit(lambda a, b, lobe=lobe: lobe(a, b))
        f(wi, wo).block_until_ready()
        best = np.inf
        for _ in range(repeats):
            t = time.perf_counter()
            f(wi, wo).block_until_ready()
            best = min(best, time.perf_counter() - t)
        rates[form] = batch / best
    return rates


def main():
    out_path = ROOT / "docs" / "tables" / "lobe_cost.json"
    results = {form: {"flops": flop_count(form), "arithmetic": ARITHMETIC[form]} for form in C_BODIES}
    with tempfile.TemporaryDirectory(prefix="fitkit_bench_") as tmp:
        folder = pathlib.Path(tmp)
        for form in C_BODIES:
            results[form]["callgrind"] = callgrind(form)
        for fast in (False, True):
            sass = sass_counts(folder, fast)
            for form in C_BODIES:
                results[form]["sass_fast" if fast else "sass"] = None if sass is None else sass.get(form)
    rates = jax_throughput()
    for form in C_BODIES:
        results[form]["jax_evals_per_s"] = rates[form]
        results[form]["jax_ratio_to_blinn"] = rates[form] / rates["blinn_powf"]
    doc = {
        "command": "python benchmarks/bench_lobe_cost.py",
        "notes": "callgrind: x86-64 instructions per call, gcc -O2, minus an empty noinline function; "
                 "sass/sass_fast: SASS instructions (sm_90, precise / -use_fast_math) minus the identity kernel; "
                 "jax: fitkit lobe(wi, wo) incl. the halfway vector, float32, jit, CPU, best of 7, batch 131072",
        "machine": {"cpu_count": os.cpu_count()},
        "forms": results,
    }
    from fitkit._atomic import write_text

    write_text(out_path, json.dumps(doc, indent=1) + "\n")
    base = results["blinn_powf"]
    print(f"{'form':16s} {'callgrind':>9s} {'ratio':>6s} {'sass':>5s} {'fast':>5s} {'flops':>5s} "
          f"{'jax Meval/s':>11s} {'jax ratio':>9s}")
    for form, r in results.items():
        cg = r["callgrind"]
        ratio = f"{cg / base['callgrind']:.2f}" if cg is not None and base["callgrind"] else "-"
        print(f"{form:16s} {cg if cg is not None else float('nan'):9.1f} {ratio:>6s} {str(r['sass']):>5s} "
              f"{str(r['sass_fast']):>5s} {r['flops']:5d} {r['jax_evals_per_s'] / 1e6:11.1f} "
              f"{r['jax_ratio_to_blinn']:9.2f}")
    print(f"wrote {out_path}")


if __name__ == "__main__":
    main()
