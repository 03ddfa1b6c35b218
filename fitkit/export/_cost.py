"""Cost of an exported model: instructions per evaluation of the generated C, by callgrind.

The exported header is compiled (``gcc -std=c99 -O2``) into a driver that evaluates it
on ``N`` fixed direction pairs above the horizon, wo near the mirror direction of wi
(so polynomial lobes are measured inside their support, where they cost the most);
the same driver with an empty evaluator is the baseline. ``valgrind --tool=callgrind`` counts the instructions executed
(``Ir``, libm's ``powf``/``sqrtf`` included); the difference divided by ``N`` is the
cost. A deterministic, machine-independent proxy for shader cost, used to rank models
(Nethercote & Seward 2007, Valgrind).
"""

from __future__ import annotations

import re
import shutil
import subprocess
import tempfile
import warnings
import pathlib

from ._c import export_c

_N = 2000

_DRIVER = r"""
#include <math.h>
#include <stdio.h>
#include "model.h"
#define N {n}
static void empty_eval(const float wi[3], const float wo[3], float out[3])
{{
    out[0] = wi[0]; out[1] = wo[1]; out[2] = wi[2] + wo[2];
}}
static float dirs[N][6];
int main(void)
{{
    unsigned s = 12345u;
    for (int i = 0; i < N; ++i) {{
        float v[6];
        for (int j = 0; j < 6; ++j) {{ s = s * 1664525u + 1013904223u; v[j] = (float)(s >> 8) / 16777216.0f * 2.0f - 1.0f; }}
        v[2] = fabsf(v[2]) + 0.05f;
        /* wo near the mirror direction of wi, so that every lobe is evaluated inside its support */
        v[3] = -v[0] + 0.1f * v[3]; v[4] = -v[1] + 0.1f * v[4]; v[5] = v[2] + 0.1f * fabsf(v[5]);
        for (int k = 0; k < 6; k += 3) {{
            float r = sqrtf(v[k] * v[k] + v[k + 1] * v[k + 1] + v[k + 2] * v[k + 2]);
            for (int j = 0; j < 3; ++j) dirs[i][k + j] = v[k + j] / r;
        }}
    }}
    volatile float sink = 0.0f;
    float out[3];
    for (int i = 0; i < N; ++i) {{
        EVAL(dirs[i], dirs[i] + 3, out);
        sink += out[0] + out[1] + out[2];
    }}
    (void)sink;
    return 0;
}}
"""


def _collected(exe: pathlib.Path, folder: pathlib.Path) -> int:
    out = folder / f"{exe.name}.callgrind"
    proc = subprocess.run(
        ["valgrind", "--tool=callgrind", f"--callgrind-out-file={out}", str(exe)],
        capture_output=True, text=True, timeout=300, check=False,
    )
    m = re.search(r"Collected\s*:\s*(\d+)", proc.stderr)
    if proc.returncode != 0 or not m:
        raise RuntimeError(f"instruction_count: valgrind failed on {exe}: {proc.stderr[-2000:]}")
    return int(m.group(1))


def per_call_instructions(driver: str, evaluators: tuple[str, str], n: int, *, headers=None) -> float:
    """Instructions per call of ``evaluators[0]`` beyond ``evaluators[1]`` in a C driver (gcc -O2, callgrind).

    The one measurement behind every instruction count in fitkit (:func:`instruction_count` of an exported
    model, ``benchmarks/bench_lobe_cost.py``'s lobe forms): ``driver`` (C99, with ``headers``, a mapping of
    file name → text, beside it) is compiled twice with ``-DEVAL=`` each evaluator, both are run under
    ``valgrind --tool=callgrind``, and the difference of the instructions executed (``Ir``) is divided by
    the ``n`` calls the driver makes. Needs gcc and valgrind on PATH (callers check).
    """
    with tempfile.TemporaryDirectory(prefix="fitkit_cost_") as tmp:
        folder = pathlib.Path(tmp)
        for name, text in (headers or {}).items():
            (folder / name).write_text(text)  # scratch folder, deleted below; not user output
        (folder / "driver.c").write_text(driver)
        counts = []
        for k, macro in enumerate(evaluators):
            exe = folder / f"eval{k}"
            cmd = ["gcc", "-std=c99", "-O2", f"-DEVAL={macro}", "-I", str(folder), str(folder / "driver.c"),
                   "-o", str(exe), "-lm"]
            proc = subprocess.run(cmd, capture_output=True, text=True, timeout=300, check=False)
            if proc.returncode != 0:
                raise RuntimeError(f"instruction_count: gcc failed: {proc.stderr[-2000:]}")
            counts.append(_collected(exe, folder))
    return (counts[0] - counts[1]) / n


def instruction_count(model, *, n: int = _N):
    """Instructions executed per evaluation of the exported C function (gcc -O2, callgrind).

    Parameters
    ----------
    model : fitkit.Model or lobe
    n : int
        Evaluations in the driver (the count is an average over them).

    Returns
    -------
    int or None
        The rounded average instruction count per call, the driver's empty-loop
        baseline subtracted; ``None`` with a ``RuntimeWarning`` giving the reason
        when gcc or valgrind is not installed.
    """
    for tool in ("gcc", "valgrind"):
        if shutil.which(tool) is None:
            warnings.warn(f"instruction_count: {tool} not found on PATH; cost unavailable", RuntimeWarning,
                          stacklevel=2)
            return None
    src = export_c(model, name="fitkit_cost")
    count = per_call_instructions(_DRIVER.format(n=int(n)), ("fitkit_cost_eval", "empty_eval"), int(n),
                                  headers={"model.h": src})
    return int(round(count))
