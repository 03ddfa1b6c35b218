"""ASTM E1392 angle-resolved scatter text (as Cornell's gonioreflectometer RGB files use it).

Layout (ASTM E1392-96, "Standard Practice for Angle Resolved Optical Scatter Measurements
on Specular or Diffuse Surfaces"; see docs/formats.md)::

    LAB_NAME Cornell University, Program of Computer Graphics     keyword lines: KEYWORD value
    SAMPLE_NAME Krylon Blue
    NUM_POINTS 1439                                               the count of records
    VARS theta_i,phi_i,theta_s,phi_s,R,G,B                        the columns of the records
                                                                  a blank line, then
    0.872665,0.000000,0.573513,0.000000,-0.000794,0.005163,0.030536   NUM_POINTS records

Angles in radians (θ from the normal, φ azimuth), values BRDF in 1/sr (no cosine factor).
The four angle columns are required by name; every other column is a channel.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from .._samples import Samples
from ._errors import FormatError, numeric_rows, read_text

__all__ = ["read_astm", "looks_like_astm"]

_ANGLES = ("theta_i", "phi_i", "theta_s", "phi_s")
_MAX_CHANNELS = 10_000


def looks_like_astm(text: str) -> bool:
    """True when the first non-blank lines are ``KEYWORD value`` lines and one of them is ``VARS``/``NUM_POINTS``."""
    for raw in text.splitlines()[:200]:
        word = raw.split(None, 1)[0] if raw.strip() else ""
        if word in ("VARS", "NUM_POINTS"):
            return True
        if word and not (word.isupper() and word.replace("_", "").isalnum() and not word[0].isdigit()):
            return False
    return False


def read_astm(path, *, negative: str = "clamp") -> Samples:
    """Read an ASTM E1392 text file.

    Parameters
    ----------
    path : path-like
    negative : {"clamp", "drop", "error", "keep"}
        Policy for negative values (the lab's colour conversion leaves some), as for
        :class:`fitkit.Samples`; the count is kept in ``provenance.n_negative``.

    Raises
    ------
    FormatError (a ValueError)
        Naming the file and line: a missing or malformed ``NUM_POINTS`` or ``VARS``, a
        ``VARS`` without the four angle columns, a record count that differs from
        ``NUM_POINTS`` (checked before the records are converted), a record with the wrong
        count of numbers, a non-number, angles outside θ ∈ [0, π/2], φ ∈ [−2π, 2π].
    """
    path = pathlib.Path(path)
    lines = read_text(path).splitlines()
    header: dict[str, tuple[int, str]] = {}
    k = 0
    while k < len(lines):
        raw = lines[k].strip()
        if raw:
            word, _, value = raw.partition(" ")
            if not (word.isupper() and word.replace("_", "").isalnum() and not word[0].isdigit()):
                break
            header.setdefault(word, (k + 1, value.strip()))
        k += 1
    for key in ("NUM_POINTS", "VARS"):
        if key not in header:
            raise FormatError(path, f"line {k + 1}" if k < len(lines) else "end of file",
                              f"a {key} line in the keyword header before the records",
                              "none" if k >= len(lines) else repr(lines[k][:60]))
    line_np, text_np = header["NUM_POINTS"]
    try:
        count = int(text_np)
    except ValueError:
        raise FormatError(path, f"line {line_np}", "NUM_POINTS followed by a positive integer", repr(text_np)) from None
    if count < 1:
        raise FormatError(path, f"line {line_np}", "NUM_POINTS followed by a positive integer", repr(text_np))
    line_vars, text_vars = header["VARS"]
    names = [v.strip() for v in text_vars.split(",")]
    lower = [v.lower() for v in names]
    missing = [a for a in _ANGLES if a not in lower]
    if missing or len(names) < 5 or len(names) > 4 + _MAX_CHANNELS or len(set(lower)) != len(lower):
        raise FormatError(path, f"line {line_vars}", "VARS naming theta_i, phi_i, theta_s, phi_s and at least one "
                          "value column, each once", repr(text_vars[:120]))
    body = [(n + 1, [c.strip() for c in lines[n].split(",")]) for n in range(k, len(lines)) if lines[n].strip()]
    if len(body) != count:
        where = f"line {body[-1][0]}" if body else "end of file"
        raise FormatError(path, where, f"NUM_POINTS = {count} records (line {line_np})", f"{len(body)} records")
    table = numeric_rows(path, body, len(names), names)
    angle = {a: table[:, lower.index(a)] for a in _ANGLES}
    for a in _ANGLES:
        lo, hi = (0.0, math.pi / 2 + 1e-6) if a.startswith("theta") else (-2 * math.pi, 2 * math.pi)
        out = (angle[a] < lo) | (angle[a] > hi)
        if out.any():
            r = int(np.argmax(out))
            rng = "[0, π/2]" if a.startswith("theta") else "[−2π, 2π]"
            raise FormatError(path, f"line {body[r][0]}, column {a!r}", f"{a} in {rng} radians", repr(angle[a][r]))
    value_cols = [c for c, v in enumerate(lower) if v not in _ANGLES]
    values = table[:, value_cols]
    channels = [names[c].lower() if names[c].lower() in ("r", "g", "b") else names[c] for c in value_cols]
    if negative == "error" and np.any(values < 0):
        r, c = np.argwhere(values < 0)[0]
        raise FormatError(path, f"line {body[r][0]}, column {names[value_cols[c]]!r}", "a non-negative BRDF value",
                          repr(values[r, c]))
    notes = [f"format: ASTM E1392 text ({count} records, columns {', '.join(names)})",
             "units: 1/sr (BRDF, no cosine factor); angles in radians in the file"]
    notes += [f"{key}: {value}" for key, (_, value) in header.items()
              if key in ("SAMPLE_NAME", "SAMPLE_TYPE", "MEAS_NAME", "LAB_NAME", "LAB_COMMENTS") and value]
    return Samples.from_angles(angle["theta_i"], angle["phi_i"], np.minimum(angle["theta_s"], math.pi / 2),
                               angle["phi_s"], values, channels=channels, negative=negative, source=str(path),
                               notes=tuple(notes))
