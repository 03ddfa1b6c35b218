"""The XLA option fitkit's own processes run with: the command line and the test suite (not the library).

XLA:CPU compiles each fused kernel through MLIR "fusion emitters" by default; its older LLVM IR emitters
compile fitkit's fit programs about a third faster, and the programs they make run as fast. Measured on this
2-core machine (``python benchmarks/profile_suite.py tests/test_fit.py tests/test_select.py``, jaxlib 0.10.2):
XLA compilation 270 → 172 worker-seconds, wall 210 → 154 s, execution ("rest") 42 → 40 s; fit_batch of
Lambert + Blinn, 300 × 2000 samples, one channel (``benchmarks/bench_fit_batch.py --B 300 --N 2000
--channels 1 --round 100``, two runs each): 0.89–1.01 ms/material with the default, 0.83–0.87 with the option.

The option is XLA's own (``--xla_cpu_use_fusion_emitters=false`` in ``XLA_FLAGS``), read once, when JAX creates
its CPU backend at the first computation: :func:`use_fast_compile` must run before that. The library never
sets it (it would change every JAX program of the user's process); a Python user can set ``XLA_FLAGS``
before the first JAX computation (docs/fitting.md, Latency). XLA aborts the whole process on a flag it does
not know, so the option is only added for the jaxlib versions checked to know it (:data:`CHECKED_JAXLIB`).
"""

from __future__ import annotations

import importlib.metadata
import os
import re

FAST_COMPILE = "--xla_cpu_use_fusion_emitters=false"
_OPTION = "xla_cpu_use_fusion_emitters"
#: jaxlib (major, minor) versions whose XLA knows the option (checked: 0.10.2)
CHECKED_JAXLIB = frozenset({(0, 10)})


def _jaxlib_version() -> tuple[int, int] | None:
    try:
        found = re.match(r"(\d+)\.(\d+)", importlib.metadata.version("jaxlib"))
    except importlib.metadata.PackageNotFoundError:
        return None
    return (int(found[1]), int(found[2])) if found else None


def use_fast_compile(environ=None) -> bool:
    """Add :data:`FAST_COMPILE` to ``environ["XLA_FLAGS"]`` (default ``os.environ``); True if it is now there.

    A setting of the option the user made (either value) is kept as it is; nothing is added for a jaxlib
    outside :data:`CHECKED_JAXLIB`.
    """
    environ = os.environ if environ is None else environ
    flags = environ.get("XLA_FLAGS", "")
    if _OPTION in flags:
        return FAST_COMPILE in flags.split()
    if _jaxlib_version() not in CHECKED_JAXLIB:
        return False
    environ["XLA_FLAGS"] = f"{flags} {FAST_COMPILE}".strip()
    return True
