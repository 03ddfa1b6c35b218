"""Cornell spectral BRDF text files (Cornell Program of Computer Graphics, as shipped with pbrt-v2).

Layout (see docs/formats.md): ``#`` starts a comment to the end of the line; all other
tokens are whitespace-separated numbers: the count n of wavelengths, the n wavelengths
in nm, then records of 4 + n numbers, θi φi θs φs in radians followed by the BRDF
value (1/sr, no cosine factor) at each wavelength.
"""

from __future__ import annotations

import math
import pathlib

import numpy as np

from .._atomic import write_text
from .._samples import Samples
from ._errors import FormatError, read_text
from ._spectral import channel_wavelength, spectral_to_rgb, wavelength_channel

__all__ = ["read_cornell", "write_cornell"]

_MAX_WAVELENGTHS = 10_000


def _tokens(path):
    """Numbers as strings, the line of each, and the leading header comments."""
    text = read_text(path)
    tokens, lines, header = [], [], []
    in_header = True  # the first block of comment lines (material name...)
    for number, raw in enumerate(text.splitlines(), start=1):
        body, sep, comment = raw.partition("#")
        if in_header:
            if sep and not body.strip() and comment.strip():
                header.append(comment.strip())
            elif header or body.strip():
                in_header = False
        parts = body.split()
        tokens.extend(parts)
        lines.extend([number] * len(parts))
    return tokens, lines, header


def read_cornell(path, *, rgb=False, negative: str = "clamp", illuminant="D65") -> Samples:
    """Read a Cornell spectral BRDF file.

    Parameters
    ----------
    path : path-like
    rgb : {False, True, "srgb"}
        ``False``: one channel per wavelength, named like ``"400nm"``. ``True`` or
        ``"srgb"``: three channels ``r, g, b`` in linear sRGB via
        :func:`fitkit.io.spectral_to_rgb` (a flat spectrum v gives (v, v, v)).
    negative : {"clamp", "drop", "error", "keep"}
        Policy for negative values (after the RGB conversion when ``rgb``), as for
        :class:`fitkit.Samples`.
    illuminant : str
        Illuminant for the RGB conversion (a key of ``colour.SDS_ILLUMINANTS``).

    Raises
    ------
    FormatError (a ValueError)
        Naming the file, the record and line and what was expected: a non-numeric
        token, a bad wavelength count, a token count that is not the header plus a
        whole number of records (checked before the records are allocated), angles
        outside θ ∈ [0, π/2], φ ∈ [−2π, 2π].
    """
    if rgb not in (False, True, "srgb"):
        raise ValueError(f"read_cornell(rgb={rgb!r}) must be False, True or 'srgb'")
    path = pathlib.Path(path)
    tokens, lines, header = _tokens(path)
    if not tokens:
        raise FormatError(path, "line 1", "the count of wavelengths", "no numbers")
    try:
        count_f = float(tokens[0])
    except ValueError:
        raise FormatError(path, f"line {lines[0]}", "the count of wavelengths (an integer)", repr(tokens[0])) from None
    if not (count_f.is_integer() and 1 <= count_f <= _MAX_WAVELENGTHS):
        raise FormatError(path, f"line {lines[0]}", f"the count of wavelengths (an integer in 1..{_MAX_WAVELENGTHS})",
                          repr(tokens[0]))
    n = int(count_f)
    record = 4 + n
    if len(tokens) < 1 + n:
        raise FormatError(path, f"line {lines[-1]} (end of file)", f"{n} wavelengths after the count",
                          f"{len(tokens) - 1}")
    rest = len(tokens) - 1 - n
    if rest == 0:
        raise FormatError(path, f"line {lines[-1]} (end of file)", f"records of {record} numbers after the wavelengths",
                          "none")
    if rest % record:
        # Checked before allocating: which record is short, and, where records are one
        # per line, the first line with the wrong count of numbers.
        first = 1 + n
        k = rest // record
        start = first + k * record
        hint = ""
        data_lines = lines[first:]
        per_line: dict[int, int] = {}
        for ln in data_lines:
            per_line[ln] = per_line.get(ln, 0) + 1
        counts = list(per_line.items())
        if sum(c == record for _, c in counts) >= 0.5 * len(counts):
            odd = next(((ln, c) for ln, c in counts if c != record), None)
            if odd is not None:
                hint = f"line {odd[0]} holds {odd[1]} numbers, not {record}"
        raise FormatError(
            path, f"record {k + 1} (line {lines[start]})",
            f"{record} numbers per record (θi φi θs φs + {n} values); the {rest} numbers after the wavelengths "
            f"are not a multiple of {record}", f"{rest - k * record} numbers in the last record", hint=hint,
        )
    try:
        numbers = np.array(tokens, dtype=np.float64)
    except ValueError:
        for tok, ln in zip(tokens, lines):
            try:
                float(tok)
            except ValueError:
                raise FormatError(path, f"line {ln}", "a number", repr(tok)) from None
        raise  # pragma: no cover
    bad = ~np.isfinite(numbers)
    if bad.any():
        k = int(np.argmax(bad))
        raise FormatError(path, f"line {lines[k]}", "a finite number", repr(tokens[k]))
    wavelengths = numbers[1:1 + n]
    if not np.all(wavelengths > 0) or (n > 1 and not np.all(np.diff(wavelengths) > 0)):
        raise FormatError(path, f"line {lines[1]}", "positive, strictly increasing wavelengths in nm",
                          f"{wavelengths[:8].tolist()}{'...' if n > 8 else ''}")
    records = numbers[1 + n:].reshape(-1, record)
    token_start = 1 + n + record * np.arange(records.shape[0])
    checks = (("θi", 0, 0.0, math.pi / 2), ("φi", 1, -2 * math.pi, 2 * math.pi),
              ("θs", 2, 0.0, math.pi / 2), ("φs", 3, -2 * math.pi, 2 * math.pi))
    for name, c, lo, hi in checks:
        out = (records[:, c] < lo) | (records[:, c] > hi)
        if out.any():
            r = int(np.argmax(out))
            tok = int(token_start[r]) + c
            rng = "[0, π/2]" if name.startswith("θ") else "[−2π, 2π]"
            raise FormatError(path, f"record {r + 1} (line {lines[tok]})", f"{name} in {rng} radians",
                              repr(tokens[tok]))
    values = records[:, 4:]
    notes = [f"format: cornell spectral text ({records.shape[0]} records × {n} wavelengths)",
             "units: 1/sr (BRDF, no cosine factor); angles in radians in the file",
             f"wavelengths: {wavelengths[0]:g}-{wavelengths[-1]:g} nm ({n} bands)"]
    notes += [f"header: {h}" for h in header]
    channels = [wavelength_channel(w) for w in wavelengths]
    if rgb:
        values = spectral_to_rgb(values, wavelengths, illuminant=illuminant)
        channels = ["r", "g", "b"]
        notes.append(f"rgb: linear sRGB from the spectra, illuminant {illuminant}, CIE 1931 2° observer, "
                     "normalised so a flat spectrum v gives (v, v, v)")
    if negative == "error":
        neg = values < 0
        if neg.any():
            r, c = np.argwhere(neg)[0]
            tok = int(token_start[r]) + 4 + (int(c) if not rgb else 0)
            raise FormatError(path, f"record {r + 1} (line {lines[tok]}), channel {channels[c]}",
                              "a non-negative BRDF value", f"{values[r, c]!r}")
    return Samples.from_angles(
        records[:, 0], records[:, 1], records[:, 2], records[:, 3], values,
        channels=channels, negative=negative, source=str(path), notes=tuple(notes),
    )


def _parse_wavelengths(channels):
    out = []
    for name in channels:
        w = channel_wavelength(name)
        if w is None:
            raise ValueError(
                f"write_cornell: channel {name!r} is not a wavelength; pass wavelengths=... "
                "(the Cornell layout is spectral: one value per wavelength)"
            )
        out.append(w)
    return np.array(out)


def write_cornell(path, samples: Samples, wavelengths=None) -> pathlib.Path:
    """Write samples in the Cornell spectral layout (atomically; floats with ``repr``).

    Parameters
    ----------
    path : path-like
    samples : Samples
        One channel per wavelength.
    wavelengths : array (C,), optional
        Wavelengths in nm; default: parsed from channel names such as ``"400nm"``.

    Notes
    -----
    One record per line, angles in radians. Values survive :func:`read_cornell`
    bit-exactly; directions go through (θ, φ) and come back within a few ulps.
    Provenance notes are written as ``#`` comments.
    """
    if not isinstance(samples, Samples):
        raise TypeError(f"write_cornell(samples=...) must be a fitkit.Samples, got {type(samples).__name__}")
    wl = _parse_wavelengths(samples.channels) if wavelengths is None else np.asarray(wavelengths, np.float64).ravel()
    if wl.size != samples.n_channels:
        raise ValueError(f"write_cornell(wavelengths=...) must have {samples.n_channels} entries (one per channel), "
                         f"got {wl.size}")
    if not np.all(np.isfinite(wl)) or not np.all(wl > 0) or (wl.size > 1 and not np.all(np.diff(wl) > 0)):
        raise ValueError("write_cornell(wavelengths=...) must be positive, strictly increasing, in nm")
    ti, pi_, to, po = samples.angles(degrees=False)
    values = np.asarray(samples.values, dtype=np.float64)
    table = np.concatenate([np.stack([ti, pi_, to, po], axis=1), values], axis=1)
    prov = samples.provenance
    out = ["# fitkit: spectral BRDF in the Cornell layout", f"# source: {prov.source}"]
    out += [f"# note: {n}".replace("\n", " ") for n in prov.notes]
    out += ["", "# num wls", str(wl.size), "", "# wls", " ".join(map(repr, wl.tolist())), "",
            "# theta_i phi_i theta_s phi_s (radians), then one BRDF value (1/sr) per wavelength"]
    out += [" ".join(map(repr, row)) for row in table.tolist()]
    return write_text(path, "\n".join(out) + "\n")
