"""Canonical CSV/TSV samples: one row per (wi, wo) pair, one column per channel.

Layout (see docs/formats.md)::

    # comment lines start with '#'; '# note: ...' lines become provenance notes
    theta_i,phi_i,theta_o,phi_o,r,g,b,weight
    30,0,30,180,0.12,0.10,0.08,1

Angles are spherical coordinates in the local frame (θ from the normal, φ azimuth),
degrees by default. Values are BRDF values in 1/sr, no cosine factor. An optional
``weight`` column (non-negative) or ``sigma`` column (positive; weight = 1/σ²) gives
per-sample weights.
"""

from __future__ import annotations

import io
import math
import pathlib

import numpy as np

from .._atomic import write_text
from .._samples import Samples
from .._validate import validate_method
from ._errors import FormatError, read_text

__all__ = ["read_csv", "write_csv"]

ANGLE_ROLES = ("theta_i", "phi_i", "theta_o", "phi_o")
_ROLES = ANGLE_ROLES + ("weight", "sigma", "channels")
_ALIASES = {
    "theta_i": ("theta_i", "thetai", "theta_in"),
    "phi_i": ("phi_i", "phii", "phi_in"),
    "theta_o": ("theta_o", "thetao", "theta_out", "theta_s", "theta_r"),
    "phi_o": ("phi_o", "phio", "phi_out", "phi_s", "phi_r"),
    "weight": ("weight", "w"),
    "sigma": ("sigma", "std", "stddev"),
}
_DELIMITERS = {",": ",", "\t": "\t", "tab": "\t", "comma": ",", " ": None, "whitespace": None}


def _split(line: str, delimiter):
    if delimiter is None:
        return line.split()
    return [cell.strip() for cell in line.split(delimiter)]


def _data_lines(path, text):
    """(line_number, text) of non-blank, non-comment lines; and the '# note:' notes."""
    lines, notes = [], []
    for number, raw in enumerate(text.splitlines(), start=1):
        stripped = raw.strip()
        if not stripped:
            continue
        if stripped.startswith("#"):
            body = stripped[1:].strip()
            if body.lower().startswith("note:"):
                notes.append(body[5:].strip())
            continue
        lines.append((number, raw))
    return lines, notes


def _is_number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _resolve_columns(path, header, header_line, columns, has_header):
    """Map roles to column indices; returns (indices dict, channel indices, channel names)."""
    lower = [h.lower() for h in header] if has_header else []

    def find(spec, role):
        if isinstance(spec, (int, np.integer)) and not isinstance(spec, bool):
            k = int(spec)
            if not 0 <= k < len(header):
                raise FormatError(path, f"line {header_line}", f"column index {role}={k} within 0..{len(header) - 1}",
                                  f"{len(header)} columns")
            return k
        if not has_header:
            raise FormatError(path, f"line {header_line}", "a header row naming the columns "
                              "(or integer column indices in columns=...)", "a row of numbers")
        name = str(spec)
        if name in header:
            return header.index(name)
        if name.lower() in lower:
            return lower.index(name.lower())
        raise FormatError(path, f"line {header_line} (header)", f"a column named '{name}' (for {role})",
                          f"columns {header}")

    columns = dict(columns or {})
    unknown = set(columns) - set(_ROLES)
    if unknown:
        raise ValueError(f"read_csv(columns=...) keys must be among {_ROLES}, got {sorted(unknown)}")
    index = {}
    for role in ANGLE_ROLES + ("weight", "sigma"):
        if role in columns:
            if columns[role] is not None:
                index[role] = find(columns[role], role)
            continue
        if has_header:
            hits = [k for k, h in enumerate(lower) if h in _ALIASES[role]]
            if len(hits) > 1:
                raise FormatError(path, f"line {header_line} (header)", f"one column for {role}",
                                  f"{[header[k] for k in hits]}")
            if hits:
                index[role] = hits[0]
            elif role in ANGLE_ROLES:
                raise FormatError(path, f"line {header_line} (header)",
                                  f"a column '{role}' (header must name {', '.join(ANGLE_ROLES)})",
                                  f"columns {header}", hint="map other names with columns={...}")
        elif role in ANGLE_ROLES:
            raise FormatError(path, f"line {header_line}", f"a header row, or columns=... giving '{role}'",
                              "a row of numbers")
    if "weight" in index and "sigma" in index:
        raise FormatError(path, f"line {header_line} (header)", "at most one of 'weight' and 'sigma'",
                          f"both ('{header[index['weight']]}', '{header[index['sigma']]}')")
    used = set(index.values())
    if "channels" in columns:
        spec = columns["channels"]
        if isinstance(spec, dict):
            names = [str(n) for n in spec]
            chan = [find(v, f"channel {n}") for n, v in spec.items()]
        else:
            chan = [find(v, "channels") for v in spec]
            names = [header[k] if has_header else f"c{j}" for j, k in enumerate(chan)]
    else:
        chan = [k for k in range(len(header)) if k not in used]
        names = [header[k] if has_header else f"c{j}" for j, k in enumerate(chan)]
    if not chan:
        raise FormatError(path, f"line {header_line} (header)", "at least one value column besides the angles",
                          f"columns {header}")
    return index, chan, names


def read_csv(path, *, degrees: bool = True, columns=None, delimiter=None, negative: str = "clamp") -> Samples:
    """Read samples from a CSV/TSV file with a header row.

    Parameters
    ----------
    path : path-like
    degrees : bool
        Angles in degrees (default) or radians.
    columns : mapping, optional
        For other layouts: maps roles ``theta_i, phi_i, theta_o, phi_o, weight, sigma``
        to column names or 0-based indices, and ``channels`` to a list of columns (or a
        dict channel name → column). Unmapped columns are ignored when ``channels`` is
        given; otherwise every column that is not an angle or weight is a channel.
        With integer indices the file may have no header row.
    delimiter : {None, ",", "\\t", " "}
        ``None`` detects it from the first row: comma, else tab, else whitespace.
    negative : {"clamp", "drop", "error", "keep"}
        Policy for negative values, as for :class:`fitkit.Samples`.

    Returns
    -------
    Samples
        ``channels`` from the header, ``provenance.source`` the path, notes with the
        format, angle unit and the file's ``# note:`` lines.

    Raises
    ------
    FormatError (a ValueError)
        Naming the file, line, column and what was expected: a missing column, a
        wrong column count, a non-numeric or non-finite cell, θ outside [0, 90°], φ
        outside [−360°, 360°], a negative weight or non-positive sigma.
    """
    path = pathlib.Path(path)
    text = read_text(path)
    lines, file_notes = _data_lines(path, text)
    if not lines:
        raise FormatError(path, "end of file", "a header row and at least one data row", "no data lines")
    if delimiter is not None:
        validate_method(delimiter, _DELIMITERS, "read_csv", "delimiter")
    first_line, first = lines[0]
    if delimiter is None:
        sep = "," if "," in first else ("\t" if "\t" in first else None)
    else:
        sep = _DELIMITERS[delimiter]
    header = _split(first, sep)
    has_header = not all(_is_number(c) for c in header)
    if has_header:
        if len(set(header)) != len(header):
            dup = sorted({h for h in header if header.count(h) > 1})
            raise FormatError(path, f"line {first_line} (header)", "distinct column names", f"duplicates {dup}")
        body = lines[1:]
    else:
        body = lines
    index, chan, names = _resolve_columns(path, header, first_line, columns, has_header)
    if not body:
        raise FormatError(path, "end of file", "at least one data row after the header", "none")
    ncol = len(header)
    counts = ([raw.count(sep) + 1 for _, raw in body] if sep is not None
              else [len(raw.split()) for _, raw in body])
    for (number, _), count in zip(body, counts):
        if count != ncol:
            raise FormatError(path, f"line {number}",
                              f"{ncol} columns" + (f" (as in the header on line {first_line})" if has_header else ""),
                              f"{count}")
    needed = [index[r] for r in ANGLE_ROLES] + chan
    extra = [index[r] for r in ("weight", "sigma") if r in index]
    needed += extra
    label = {k: (header[k] if has_header else f"#{k}") for k in range(ncol)}
    rows = None
    try:  # fast path (NumPy's C parser); any failure is diagnosed cell by cell below
        data = np.loadtxt(io.StringIO("\n".join(raw for _, raw in body)), dtype=np.float64, delimiter=sep,
                          usecols=needed, ndmin=2, comments=None)
        if data.shape != (len(body), len(needed)):
            raise ValueError("shape")
    except ValueError:
        data = None
    if data is None:
        rows = [_split(raw, sep) for _, raw in body]
        try:
            data = np.array([[row[k] for k in needed] for row in rows], dtype=np.float64)
        except ValueError:
            data = None
    if data is None:
        for (number, _), row in zip(body, rows):
            for k in needed:
                try:
                    float(row[k])
                except ValueError:
                    raise FormatError(path, f"line {number}, column '{label[k]}' ({k + 1})", "a number",
                                      repr(row[k])) from None
        raise AssertionError("unreachable: numpy and float() disagree")  # pragma: no cover

    def cell(r, k):
        return (rows[r] if rows is not None else _split(body[r][1], sep))[k]
    bad = ~np.isfinite(data)
    if bad.any():
        r, c = np.argwhere(bad)[0]
        k = needed[c]
        raise FormatError(path, f"line {body[r][0]}, column '{label[k]}' ({k + 1})", "a finite number",
                          repr(cell(r, k)))
    unit = "degrees" if degrees else "radians"
    full = 90.0 if degrees else math.pi / 2
    turn = 360.0 if degrees else 2 * math.pi
    for c, role in enumerate(ANGLE_ROLES):
        col = data[:, c]
        lo, hi = (0.0, full) if role.startswith("theta") else (-turn, turn)
        out = (col < lo) | (col > hi)
        if out.any():
            r = int(np.argmax(out))
            k = index[role]
            hint = ""
            if not degrees and role.startswith("theta") and col.max() <= 90.0:
                hint = "angles are read as radians; if the file is in degrees pass degrees=True"
            sym = "θ" if role.startswith("theta") else "φ"
            bounds = "[0, 90] degrees" if degrees and sym == "θ" else (
                "[0, π/2] radians" if sym == "θ" else f"[{-turn:g}, {turn:g}] {unit}")
            raise FormatError(path, f"line {body[r][0]}, column '{label[k]}' ({k + 1})",
                              f"{role} ({sym}) in {bounds}", repr(cell(r, k)), hint=hint)
    values = data[:, 4:4 + len(chan)]
    weights = None
    if "weight" in index:
        weights = data[:, -1]
        badw = weights < 0
        if badw.any():
            r = int(np.argmax(badw))
            k = index["weight"]
            raise FormatError(path, f"line {body[r][0]}, column '{label[k]}' ({k + 1})", "a non-negative weight",
                              repr(cell(r, k)))
    elif "sigma" in index:
        sigma = data[:, -1]
        bads = sigma <= 0
        if bads.any():
            r = int(np.argmax(bads))
            k = index["sigma"]
            raise FormatError(path, f"line {body[r][0]}, column '{label[k]}' ({k + 1})",
                              "a positive sigma (weight = 1/sigma^2)", repr(cell(r, k)))
        weights = 1.0 / sigma**2
    if negative == "error":
        neg = values < 0
        if neg.any():
            r, c = np.argwhere(neg)[0]
            k = chan[c]
            raise FormatError(path, f"line {body[r][0]}, column '{label[k]}' ({k + 1})", "a non-negative BRDF value",
                              repr(cell(r, k)))
    notes = [f"format: csv ({'comma' if sep == ',' else 'tab' if sep == chr(9) else 'whitespace'}-separated)",
             f"angles: {unit}", "units: 1/sr (BRDF, no cosine factor)"]
    if "sigma" in index:
        notes.append(f"weights: 1/sigma^2 from column '{label[index['sigma']]}'")
    notes += [n for n in file_notes if n not in notes]
    return Samples.from_angles(
        data[:, 0], data[:, 1], data[:, 2], data[:, 3], values, weights, degrees=degrees,
        channels=names, negative=negative, source=str(path), notes=tuple(notes),
    )


def write_csv(path, samples: Samples, degrees: bool = True, *, delimiter: str = ",") -> pathlib.Path:
    """Write samples as canonical CSV (atomically; floats written with ``repr``).

    Values and weights survive :func:`read_csv` bit-exactly; directions go through
    (θ, φ) and come back to within a few ulps. A ``weight`` column is written only
    when some weight differs from one. Provenance notes become ``# note:`` lines.

    Parameters
    ----------
    path : path-like
    samples : Samples
    degrees : bool
        Write angles in degrees (default) or radians (read back with ``degrees=False``).
    delimiter : {",", "\\t"}
    """
    if not isinstance(samples, Samples):
        raise TypeError(f"write_csv(samples=...) must be a fitkit.Samples, got {type(samples).__name__}")
    if delimiter not in (",", "\t"):
        raise ValueError(f"write_csv(delimiter={delimiter!r}) must be ',' or '\\t'")
    reserved = {a for names in _ALIASES.values() for a in names}
    for name in samples.channels:
        if (not name or name.lower() in reserved or any(ch in name for ch in (",", "\t", "#", "\n", " "))
                or _is_number(name)):
            raise ValueError(
                f"write_csv: channel name {name!r} cannot be a CSV column (must be non-empty, not numeric, "
                f"not an angle/weight name, without commas, tabs, spaces or '#')"
            )
    angles = samples.angles(degrees=degrees)
    values = np.asarray(samples.values, dtype=np.float64)
    weights = np.asarray(samples.weights, dtype=np.float64)
    with_weight = bool(np.any(weights != 1.0))
    cols = [np.asarray(a, dtype=np.float64) for a in angles] + [values[:, c] for c in range(values.shape[1])]
    if with_weight:
        cols.append(weights)
    table = np.stack(cols, axis=1)
    prov = samples.provenance
    head = ["# fitkit samples: BRDF values in 1/sr (no cosine factor); angles in "
            + ("degrees" if degrees else "radians"),
            f"# source: {prov.source}"]
    head += [f"# note: {n}" for n in prov.notes]
    head.append(delimiter.join(list(ANGLE_ROLES) + list(samples.channels) + (["weight"] if with_weight else [])))
    body = [delimiter.join(map(repr, row)) for row in table.tolist()]
    return write_text(path, "\n".join(head + body) + "\n")
