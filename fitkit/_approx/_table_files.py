"""Approximation tables as data: the :class:`Table` record, its interpolation rule, and its files.

Formats (chosen from the extension): ``.json`` (float64, readable back with
:func:`read_approximation_table`), ``.h`` (C99 arrays + an evaluation function),
``.glsl`` / ``.hlsl`` (constant arrays + the same function), ``.exr`` (a 1-D lookup
texture, one float32 channel per column, width = rows, metadata in a header
attribute; readable back too). Every file is written atomically (``fitkit._atomic``).
Layout in the manner of colour-science's Jakob 2019 coefficient tables: a magic
string, a version, explicit precision, and a reader that rejects a wrong file. The
tables are made by ``fitkit._approx._tables``.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib

import numpy as np

from .._atomic import write_text
from .._lobes import PolyLobe, Scaled
from .._validate import validate_method
from ..export import read_exr_table, write_exr_table
from ..export._c import C99
from .._door.names import check_name
from ..export._glsl import GLSL
from ..export._hlsl import HLSL

#: the lobes an approximation table can tabulate (``approximation_table(target=…)``)
TARGET_LOBES = ("blinn", "phong")
MAGIC = "fitkit.approximation_table"
VERSION = 1
INTERPOLATION_RULE = (
    "between rows i, i+1 with n_i <= n <= n_{i+1}: t = (ln n - ln n_i)/(ln n_{i+1} - ln n_i); "
    "c_k, log1m_u0 = log(1 - u0) and ln(normalization) are each linear in t; u0 = 1 - exp(log1m_u0); "
    "clamped to the first/last row outside [n_0, n_last]"
)
EVALUATION = "f(u) = normalization * sum_k c_k s^k, s = (u - u0)/(1 - u0), for u = N.H >= u0; 0 below"
FORMATS = ("json", "c", "glsl", "hlsl", "exr")
EXTENSIONS = {".json": "json", ".h": "c", ".glsl": "glsl", ".hlsl": "hlsl", ".exr": "exr"}
SUFFIXES = {"json": ".json", "c": ".h", "glsl": ".glsl", "hlsl": ".hlsl", "exr": ".exr"}
_MAX_ROWS = 1 << 16
_MAX_DEGREE = 12


def interpolate_rows(exponents, log1m_u0, normalization, coeffs, n):
    """The interpolation rule of the module docstring (NumPy): (coeffs, u0, normalization) at n."""
    x = np.log(np.asarray(exponents, float))
    ln = math.log(float(n))
    if ln <= x[0]:
        i, t = 0, 0.0
    elif ln >= x[-1]:
        i, t = len(x) - 2, 1.0
    else:
        i = int(np.searchsorted(x, ln, side="right") - 1)
        i = min(max(i, 0), len(x) - 2)
        t = (ln - x[i]) / (x[i + 1] - x[i])
    if len(x) == 1:
        return np.asarray(coeffs[0], float), 1.0 - math.exp(log1m_u0[0]), float(normalization[0])
    c = (1 - t) * coeffs[i] + t * coeffs[i + 1]
    lu = (1 - t) * log1m_u0[i] + t * log1m_u0[i + 1]
    ln_norm = (1 - t) * math.log(normalization[i]) + t * math.log(normalization[i + 1])
    return np.asarray(c, float), 1.0 - math.exp(lu), math.exp(ln_norm)


@dataclasses.dataclass(frozen=True)
class Table:
    """A table of PolyLobe approximations over exponents (module docstring).

    Attributes
    ----------
    exponents, cutoffs, log1m_cutoffs, normalization, max_error, energy_error : ndarray (R,)
    coeffs : ndarray (R, K + 1)
        Coefficients of p(s) at unit peak (the target uⁿ has peak 1).
    metadata : dict
        Target, degree, rule, evaluation, interpolation error, provenance.
    """

    exponents: np.ndarray
    cutoffs: np.ndarray
    log1m_cutoffs: np.ndarray
    normalization: np.ndarray
    coeffs: np.ndarray
    max_error: np.ndarray
    energy_error: np.ndarray
    metadata: dict

    @property
    def degree(self) -> int:
        return self.coeffs.shape[1] - 1

    @property
    def rows(self) -> int:
        return self.exponents.shape[0]

    def interpolate(self, n):
        """(coeffs, u0, normalization) at exponent n by the table's interpolation rule."""
        return interpolate_rows(self.exponents, self.log1m_cutoffs, self.normalization, self.coeffs, n)

    def lobe(self, n):
        """``Scaled(PolyLobe(coeffs, u0), normalization)`` at n (interpolated): unit normal albedo."""
        c, u0, norm = self.interpolate(n)
        return Scaled(PolyLobe(c, u0), norm)

    def columns(self) -> dict:
        """Named columns, in file order."""
        cols = {"n": self.exponents, "u0": self.cutoffs, "log1m_u0": self.log1m_cutoffs,
                "normalization": self.normalization}
        for k in range(self.degree + 1):
            cols[f"c{k}"] = self.coeffs[:, k]
        cols["max_error"] = self.max_error
        cols["energy_error"] = self.energy_error
        return cols

    def write(self, path, format: str | None = None, *, name: str | None = None) -> pathlib.Path:
        """Write the table atomically; ``format`` from the extension when omitted.

        Parameters
        ----------
        path : path-like
        format : {"json", "c", "glsl", "hlsl", "exr"}, optional
            Default from the extension: .json, .h, .glsl, .hlsl, .exr.
        name : str, optional
            Symbol prefix in C/GLSL/HLSL (default ``fitkit_approx_deg{K}``).
        """
        path = pathlib.Path(path)
        if format is None:
            format = EXTENSIONS.get(path.suffix.lower())
            if format is None:
                raise ValueError(f"{path}: cannot infer the table format from extension {path.suffix!r}; "
                                 f"use one of {sorted(EXTENSIONS)} or pass format= (one of {list(FORMATS)})")
        validate_method(format, WRITERS, "Table.write", "format")
        name = check_name(name or f"fitkit_approx_deg{self.degree}", "Table.write")
        return WRITERS[format](self, path, name)


# -- building ---------------------------------------------------------------------------------

def _to_json(table: Table) -> str:
    cols = table.columns()
    doc = {"magic": MAGIC, "version": VERSION, "precision": "float64", "metadata": table.metadata,
           "columns": list(cols), "rows": [[float(cols[c][r]) for c in cols] for r in range(table.rows)]}
    return json.dumps(doc, indent=1, allow_nan=False) + "\n"


def _write_json(table, path, name):
    return write_text(path, _to_json(table))


def _meta_comment(table: Table, lead: str) -> str:
    m = table.metadata
    lines = [f"fitkit approximation table v{VERSION}: target {m['target']}, degree {m['degree']}, "
             f"{table.rows} rows, n in [{table.exponents[0]:g}, {table.exponents[-1]:g}]",
             EVALUATION, "Interpolation: " + INTERPOLATION_RULE,
             f"Max error relative to peak over rows: {m['max_row_error']:.4g}"]
    if "interpolation" in m:
        it = m["interpolation"]
        lines.append(f"Interpolated (midpoints): max error {it['max_error']:.4g}, "
                     f"energy error {it['energy_error']:.3g}")
    lines.append("Generated by fitkit.write_approximation_tables; float32 values.")
    return "\n".join(f"{lead} {x}" for x in lines)


def _array(lang: str, ctype: str, name: str, values, dims: str) -> str:
    lit = _DIALECTS[lang].lit  # the exporters' float32 literals (shortest round-trip, suffix per language)
    values = np.asarray(values)
    if values.ndim == 2 and lang != "glsl":
        vals = ", ".join("{ " + ", ".join(lit(v) for v in row) + " }" for row in values)
    else:
        vals = ", ".join(lit(v) for v in np.ravel(values))
    if lang == "c":
        return f"static const float {name}{dims} = {{ {vals} }};"
    if lang == "hlsl":
        return f"static const float {name}{dims} = {{ {vals} }};"
    count = np.size(values)
    return f"const float {name}[{count}] = float[{count}]({vals});"


_C_EVAL = r"""
/* Normalized lobe value at u = N.H for exponent n, by the table's interpolation rule. */
static inline float {P}_eval(float u, float n)
{{
    float ln = logf(n);
    int i = 0;
    while (i < {P}_ROWS - 2 && ln > {P}_log_n[i + 1]) ++i;
    float t = {P}_ROWS > 1 ? (ln - {P}_log_n[i]) / ({P}_log_n[i + 1] - {P}_log_n[i]) : 0.0f;
    t = t < 0.0f ? 0.0f : (t > 1.0f ? 1.0f : t);
    int j = {P}_ROWS > 1 ? i + 1 : i;
    float u0 = 1.0f - expf((1.0f - t) * {P}_log1m_u0[i] + t * {P}_log1m_u0[j]);
    if (u < u0) return 0.0f;
    float s = (u - u0) / (1.0f - u0);
    float p = 0.0f;
    for (int k = {P}_DEGREE; k >= 0; --k)
        p = p * s + ((1.0f - t) * {P}_coeffs[i][k] + t * {P}_coeffs[j][k]);
    return expf((1.0f - t) * {P}_log_norm[i] + t * {P}_log_norm[j]) * p;
}}
"""


def _shader_eval(lang: str, P: str, K: int) -> str:
    f = "float"
    idx = (lambda a, k: f"{P}_coeffs[({a}) * {K + 1} + ({k})]") if lang == "glsl" else \
          (lambda a, k: f"{P}_coeffs[{a}][{k}]")
    return f"""
// Normalized lobe value at u = N.H for exponent n, by the table's interpolation rule.
{f} {P}_eval({f} u, {f} n)
{{
    {f} ln = log(n);
    int i = 0;
    for (int m = 0; m < {P}_ROWS - 2; ++m) {{ if (ln > {P}_log_n[m + 1]) i = m + 1; }}
    int j = min(i + 1, {P}_ROWS - 1);
    {f} t = (j > i) ? clamp((ln - {P}_log_n[i]) / ({P}_log_n[j] - {P}_log_n[i]), 0.0, 1.0) : 0.0;
    {f} u0 = 1.0 - exp(mix({P}_log1m_u0[i], {P}_log1m_u0[j], t));
    if (u < u0) return 0.0;
    {f} s = (u - u0) / (1.0 - u0);
    {f} p = 0.0;
    for (int k = {K}; k >= 0; --k) p = p * s + mix({idx('i', 'k')}, {idx('j', 'k')}, t);
    return exp(mix({P}_log_norm[i], {P}_log_norm[j], t)) * p;
}}
""".replace("mix(", "lerp(" if lang == "hlsl" else "mix(")


def _source(table: Table, lang: str, P: str) -> str:
    R, K = table.rows, table.degree
    lead = "//" if lang != "c" else " *"
    parts = []
    if lang == "c":
        guard = P.upper() + "_H"
        parts += [f"/*\n{_meta_comment(table, ' *')}\n */", f"#ifndef {guard}", f"#define {guard}",
                  "#include <math.h>", f"#define {P}_ROWS {R}", f"#define {P}_DEGREE {K}"]
    else:
        parts += [_meta_comment(table, lead), f"#define {P}_ROWS {R}", f"#define {P}_DEGREE {K}"]
    parts.append(_array(lang, "float", f"{P}_n", table.exponents, f"[{P}_ROWS]"))
    parts.append(_array(lang, "float", f"{P}_log_n", np.log(table.exponents), f"[{P}_ROWS]"))
    parts.append(_array(lang, "float", f"{P}_u0", table.cutoffs, f"[{P}_ROWS]"))
    parts.append(_array(lang, "float", f"{P}_log1m_u0", table.log1m_cutoffs, f"[{P}_ROWS]"))
    parts.append(_array(lang, "float", f"{P}_log_norm", np.log(table.normalization), f"[{P}_ROWS]"))
    dims = f"[{P}_ROWS][{K + 1}]"
    parts.append(_array(lang, "float", f"{P}_coeffs", table.coeffs, dims))
    parts.append((_C_EVAL.format(P=P) if lang == "c" else _shader_eval(lang, P, K)).strip("\n"))
    if lang == "c":
        parts.append(f"#endif /* {guard} */")
    return "\n".join(parts) + "\n"


def _writer(lang):
    def write(table, path, name):
        return write_text(path, _source(table, lang, name))
    return write


def _write_exr(table, path, name):
    cols = {k: np.asarray(v, np.float32) for k, v in table.columns().items()}
    attrs = {"fitkit.approx.magic": MAGIC, "fitkit.approx.version": str(VERSION),
             "fitkit.approx.metadata": json.dumps(table.metadata, allow_nan=False)}
    return write_exr_table(path, cols, attributes=attrs)


_DIALECTS = {"c": C99, "glsl": GLSL, "hlsl": HLSL}

WRITERS = {"json": _write_json, "c": _writer("c"), "glsl": _writer("glsl"), "hlsl": _writer("hlsl"),
           "exr": _write_exr}


# -- reading ----------------------------------------------------------------------------------

def _from_columns(path, cols: dict, meta: dict) -> Table:
    need = ["n", "u0", "log1m_u0", "normalization", "max_error", "energy_error"]
    for c in need + ["c0"]:
        if c not in cols:
            raise ValueError(f"{path}: column {c!r} missing (found {sorted(cols)})")
    K = 0
    while f"c{K + 1}" in cols:
        K += 1
    if K > _MAX_DEGREE:
        raise ValueError(f"{path}: degree {K} exceeds {_MAX_DEGREE}")
    arr = {k: np.asarray(v, float) for k, v in cols.items()}
    R = arr["n"].shape[0]
    for k, v in arr.items():
        if v.shape != (R,):
            raise ValueError(f"{path}: column {k!r} has shape {v.shape}, expected ({R},)")
    if R == 0 or not np.all(np.isfinite(arr["n"])) or np.any(np.diff(arr["n"]) <= 0):
        raise ValueError(f"{path}: column 'n' must be finite and strictly increasing")
    coeffs = np.stack([arr[f"c{k}"] for k in range(K + 1)], axis=1)
    return Table(arr["n"], arr["u0"], arr["log1m_u0"], arr["normalization"], coeffs, arr["max_error"],
                 arr["energy_error"], meta)


def read_approximation_table(path) -> Table:
    """Read a table written by :meth:`Table.write` as ``.json`` (float64) or ``.exr`` (float32).

    Raises
    ------
    ValueError
        Naming the file and the field, for a file that is not a fitkit approximation
        table, a wrong version, or inconsistent columns.
    """
    path = pathlib.Path(path)
    if path.suffix.lower() == ".exr":
        cols, attrs = read_exr_table(path)
        if attrs.get("fitkit.approx.magic") != MAGIC:
            raise ValueError(f"{path}: not a fitkit approximation table (header 'fitkit.approx.magic' missing)")
        if attrs.get("fitkit.approx.version") != str(VERSION):
            raise ValueError(f"{path}: table version {attrs.get('fitkit.approx.version')!r}, expected {VERSION}")
        try:
            meta = json.loads(attrs.get("fitkit.approx.metadata", "{}"))
        except ValueError as err:
            raise ValueError(f"{path}: malformed header attribute 'fitkit.approx.metadata'") from err
        return _from_columns(path, cols, meta)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    if path.stat().st_size > 64 << 20:
        raise ValueError(f"{path}: {path.stat().st_size} bytes is too large for an approximation table")
    try:
        doc = json.loads(path.read_text(encoding="utf-8"))
    except (ValueError, UnicodeDecodeError) as err:
        raise ValueError(f"{path}: not JSON ({err})") from err
    if not isinstance(doc, dict) or doc.get("magic") != MAGIC:
        raise ValueError(f"{path}: not a fitkit approximation table (field 'magic' must be {MAGIC!r})")
    if doc.get("version") != VERSION:
        raise ValueError(f"{path}: field 'version' is {doc.get('version')!r}, expected {VERSION}")
    names, rows = doc.get("columns"), doc.get("rows")
    if not isinstance(names, list) or not isinstance(rows, list) or len(rows) > _MAX_ROWS:
        raise ValueError(f"{path}: fields 'columns' and 'rows' must be lists (at most {_MAX_ROWS} rows)")
    if any(not isinstance(r, list) or len(r) != len(names) for r in rows):
        raise ValueError(f"{path}: every row must have {len(names)} values (field 'columns')")
    data = np.array(rows, dtype=float).reshape(len(rows), len(names))
    return _from_columns(path, {c: data[:, i] for i, c in enumerate(names)}, doc.get("metadata", {}))


