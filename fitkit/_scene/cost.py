"""The cost of a spec for model selection: instructions per evaluation of its exported C.

:func:`spec_cost` measures the exported C of :func:`canonical_model` (a representative instance of the
spec, each family's ``canonical`` parameters) with callgrind, cached per spec, fitkit version and tool
versions in the cache folder; :func:`estimate_cost` is the compiler-free estimate from each family's
``cost`` (``fitkit._families``), calibrated against those counts (docs/select.md).
"""

from __future__ import annotations

import functools
import json
import shutil

import numpy as np

from .._atomic import write_text
from .._cachedir import cache_folder
from .._families import FAMILIES
from .._model import Model
from .._spec import parse_spec
from .._validate import validate_method
from .._version import __version__
from ..export import instruction_count

__all__ = ["canonical_model", "estimate_cost", "spec_cost"]

# Operation counts of the exported C (float32, RGB), from fitkit/export/_codegen.py's formulas,
# with the weight of a libm call (powf ≈ 70 instructions, the Fresnel factor's powf included)
# calibrated once against callgrind (gcc 12 -O2, x86-64) on the canonical models: a horizon
# test, a halfway vector when any lobe needs one, per lobe its shape (each family's record:
# ``fitkit._families``, ``cost``) and 3 multiply-adds.
_SETUP = 4
_HALFWAY = 12
_PER_LOBE_CHANNELS = 3
_FRESNEL = 50  # wi·h and Schlick's (1 − c)^5 through powf


def estimate_cost(spec) -> int:
    """Operation-count estimate of the exported C function's cost (no compiler needed).

    The fallback of :func:`select_model` when gcc or valgrind is absent: 4 for the horizon
    test, 12 for the halfway vector when any lobe is specular, per lobe its shape (its family's
    ``cost``: polyN: cutoff test, rescaling and N Horner multiply-adds, 2N + 4; ndfpolyN: 2N + 71
    for the normalisation and masking; blinn 79, phong 85, lyon 80 — a powf; schlick 10; ggx 65),
    50 for a Schlick Fresnel factor, and 3 per lobe for the RGB multiply-adds. The weights
    were calibrated against callgrind counts of :func:`canonical_model` (docs/select.md),
    so the estimate ranks like the measurement; it is not a measurement.
    """
    spec = parse_spec(spec)
    total = _SETUP + (_HALFWAY if any(t.name != "lambert" for t in spec.terms) else 0)
    for t in spec.terms:
        total += FAMILIES[t.name].cost(t.degree) + (_FRESNEL if t.fresnel else 0) + _PER_LOBE_CHANNELS
    return int(total)


_COST_CACHE: dict[str, int] = {}


def canonical_model(spec):
    """An RGB :class:`fitkit.Model` of ``spec``'s structure with fixed, representative values.

    Its exported C is what :func:`select_model` measures: the cost of a spec, not of one
    fit's parameter values (a fitted cutoff near 1 would let the driver skip the Horner
    evaluation for most directions and make poly2 … poly12 look equally cheap). The values
    are each family's ``canonical`` parameters (``fitkit._families``), f0 = 0.04.
    """
    import jax.numpy as jnp

    spec = parse_spec(spec)
    lobes = []
    for t in spec.terms:
        nat = list(FAMILIES[t.name].canonical(t.degree)) + ([0.04] if t.fresnel else [])
        lobes.append(t.lobe_from_natural(jnp.asarray(nat, float)))
    return Model(lobes, np.full((len(lobes), 3), 0.1), channels=("r", "g", "b"))


def spec_cost(spec, *, source: str = "callgrind") -> int:
    """Cost of a spec: callgrind instructions per evaluation of its exported C, or the estimate.

    ``source="callgrind"`` measures :func:`canonical_model` with
    :func:`fitkit.export.instruction_count` (cached per canonical spec string, ≈ 1 s on a
    miss); ``"estimate"`` returns :func:`estimate_cost`.
    """
    spec = parse_spec(spec)
    if source == "estimate":
        return estimate_cost(spec)
    validate_method(source, ("callgrind", "estimate"), "spec_cost", "source")
    key = str(spec)
    if key not in _COST_CACHE:
        stored = _stored_cost(key)
        if stored is None:
            count = instruction_count(canonical_model(spec))
            if count is None:
                raise RuntimeError("spec_cost: gcc or valgrind not found on PATH")
            stored = int(count)
            _store_cost(key, stored)
        _COST_CACHE[key] = stored
    return _COST_CACHE[key]


def _cost_path(key: str):
    """The cache file of a spec's callgrind count (None without the persistent cache): keyed by the spec,
    the fitkit version and the compiler's and valgrind's version lines, which decide the count."""
    import hashlib

    folder = cache_folder()
    tools = _tool_versions()
    if folder is None or tools is None:
        return None, None
    ident = json.dumps([key, __version__, tools])
    return folder / "cost" / (hashlib.sha256(ident.encode()).hexdigest()[:32] + ".json"), ident


@functools.lru_cache(maxsize=1)
def _tool_versions():
    """The first ``--version`` line of gcc and valgrind (None when either cannot be run)."""
    import subprocess

    try:
        return [subprocess.run([tool, "--version"], capture_output=True, text=True, timeout=10).stdout
                .splitlines()[:1] for tool in ("gcc", "valgrind")]
    except (OSError, subprocess.SubprocessError):
        return None


def _stored_cost(key: str):
    path, ident = _cost_path(key)
    if path is None:
        return None
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
        count = doc.get("count") if doc.get("key") == ident else None
        return int(count) if isinstance(count, int) and 0 < count < 10**9 else None
    except (OSError, ValueError, TypeError, AttributeError):
        return None


def _store_cost(key: str, count: int):
    path, ident = _cost_path(key)
    if path is None:
        return
    try:
        path.parent.mkdir(parents=True, exist_ok=True)
        write_text(path, json.dumps({"key": ident, "count": count}))
    except OSError:  # a read-only cache folder: measure again next time
        pass


def have_callgrind() -> bool:
    return shutil.which("gcc") is not None and shutil.which("valgrind") is not None


