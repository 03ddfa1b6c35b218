"""One entry point for reading and writing: the format chosen by content and extension."""

from __future__ import annotations

import inspect
import pathlib

from .._door.paths import existing_data_file
from .._validate import validate_method
from ._alta import read_alta
from ._astm import looks_like_astm, read_astm
from ._cornell import read_cornell, write_cornell
from ._csv import read_csv, write_csv
from ._merl import read_merl, write_merl
from ._rgl import read_rgl
from ._tensorfile import MAGIC as _TENSOR_MAGIC

__all__ = ["FORMATS", "detect_format", "read", "write"]  # read_samples: public as fitkit.read_samples

#: Format name → (reader, writer or None for a read-only format, extensions, one-line description).
FORMATS = {
    "csv": (read_csv, write_csv, (".csv", ".tsv", ".txt"),
            "CSV/TSV with a header row theta_i,phi_i,theta_o,phi_o,<channels>[,weight|sigma]"),
    "cornell": (read_cornell, write_cornell, (".brdf",),
                "Cornell spectral text: wavelength count, wavelengths, records θi φi θs φs + values"),
    "merl": (read_merl, write_merl, (".binary",),
             "MERL .binary: int32 dims 90 90 180 + three float64 planes"),
    "rgl": (read_rgl, None, (".bsdf",),
            "RGL (EPFL) material database tensor file: magic 'tensor_file', VNDF-warped tables (read only)"),
    "astm": (read_astm, None, (".astm",),
             "ASTM E1392 text: KEYWORD header with NUM_POINTS and VARS, comma-separated records (read only)"),
    "alta": (read_alta, None, (".alta",),
             "ALTA text data (.dat recognised by its #DIM header): #DIM, #PARAM_IN, #PARAM_OUT header, one record "
             "per line (read only)"),
}
_SNIFF_BYTES = 4096


def _listing() -> str:
    return "; ".join(f"{name} ({', '.join(ext)}): {desc}" for name, (_, _, ext, desc) in FORMATS.items())


def _by_extension(path: pathlib.Path):
    suffix = path.suffix.lower()
    for name, (_, _, exts, _) in FORMATS.items():
        if suffix in exts:
            return name
    return None


def detect_format(path) -> str:
    """The format name of a file: from its first bytes, the extension deciding ties.

    A file starting with the magic ``tensor_file\\0``, or any ``.bsdf`` file, is RGL's; other binary content
    (NUL bytes or not UTF-8) is MERL. Text with a ``#DIM`` header line is ALTA's; text whose
    first lines are ``KEYWORD value`` lines naming ``VARS`` or ``NUM_POINTS`` is ASTM E1392.
    (``.alta`` text is always ALTA's, so that its reader names a missing ``#DIM``.)
    Other text whose first non-comment line
    holds a word (a header row) is CSV; text whose first number is an integer alone on
    its line, or any numeric text with a ``.brdf`` extension, is Cornell; a numeric
    first row with a CSV extension is a header-less CSV.

    Raises
    ------
    ValueError
        Naming the file and listing the formats, when neither content nor extension tells.
    """
    path = existing_data_file(path)
    with open(path, "rb") as fh:
        head = fh.read(_SNIFF_BYTES)
    by_ext = _by_extension(path)
    if head.startswith(_TENSOR_MAGIC) or by_ext == "rgl":
        return "rgl"  # a .bsdf without the magic: the RGL reader names what it found
    try:
        text = head.decode("utf-8")
        binary = "\x00" in text
    except UnicodeDecodeError as err:
        binary = err.start < len(head) - 4  # a multi-byte character cut by the sniff window is still text
        text = head[:err.start].decode("utf-8")
    if binary:
        if by_ext in ("csv", "cornell", "astm", "alta"):
            return by_ext  # a text format's reader names the first byte that is not UTF-8 (UTF-16, say)
        return "merl"
    if path.suffix.lower() == ".alta" or any(raw.strip().upper().startswith(("#DIM", "#PARAM_IN"))
                                             for raw in text.splitlines()[:100]):
        return "alta"
    if looks_like_astm(text):
        return "astm"
    for raw in text.splitlines():
        body = raw.split("#", 1)[0].strip() if not raw.lstrip().startswith("#") else ""
        if not body:
            continue
        cells = body.replace(",", " ").replace("\t", " ").split()
        if not cells:  # a line of separators only
            continue
        numeric = True
        for c in cells:
            try:
                float(c)
            except ValueError:
                numeric = False
                break
        if not numeric:
            return "csv"
        if by_ext in ("csv", "cornell"):
            return by_ext
        if float(cells[0]).is_integer() and "," not in body:
            return "cornell"
        break
    if by_ext is not None:
        return by_ext
    raise ValueError(f"{path}: cannot tell the file format from its content or extension; expected one of: "
                     f"{_listing()}; or pass format=...")


def _call(kind: str, name: str, func, args, options):
    params = inspect.signature(func).parameters
    unknown = [k for k in options if k not in params or params[k].kind is inspect.Parameter.POSITIONAL_ONLY]
    if unknown:
        valid = [k for k, p in params.items() if p.kind is inspect.Parameter.KEYWORD_ONLY or
                 (p.default is not inspect.Parameter.empty)]
        raise TypeError(f"fitkit.io.{kind}: options {unknown} do not apply to the {name!r} format "
                        f"({func.__name__}); its options: {valid}")
    return func(*args, **options)


def _check_format(kind: str, fmt):
    validate_method(fmt, FORMATS, f"fitkit.io.{kind}", "format")


def read(path, format: str | None = None, **options):
    """Read measured samples from a file, choosing the reader by content and extension.

    Parameters
    ----------
    path : path-like
    format : {None, "csv", "cornell", "merl", "rgl", "astm", "alta"}
        Force a reader; ``None`` detects it (:func:`detect_format`).
    **options
        Passed to the reader (:func:`read_csv`, :func:`read_cornell`, :func:`read_merl`,
        :func:`read_rgl`, :func:`read_astm`, :func:`read_alta`).

    Returns
    -------
    Samples
        With provenance: ``source`` = the path, channel names, notes (format, units, scales...).

    Raises
    ------
    FileNotFoundError, FormatError (a ValueError) naming the file and location, or
    ValueError listing the formats when the format is unknown.
    """
    path = existing_data_file(path)
    fmt = detect_format(path) if format is None else format
    _check_format("read", fmt)
    return _call("read", fmt, FORMATS[fmt][0], (path,), options)


def write(path, samples, format: str | None = None, **options):
    """Write samples (or, for MERL, a model/table) in the format named by ``format`` or the extension.

    ``.csv``/``.txt`` → :func:`write_csv`, ``.tsv`` → :func:`write_csv` with a tab
    delimiter, ``.brdf`` → :func:`write_cornell` (wavelengths from channel names like
    ``"400nm"`` unless ``wavelengths=`` is given), ``.binary`` → :func:`write_merl`.
    Every write is atomic.
    """
    path = pathlib.Path(path)
    fmt = format if format is not None else _by_extension(path)
    if fmt is None:
        raise ValueError(f"{path}: cannot tell the output format from the extension {path.suffix!r}; expected one "
                         f"of: {_listing()}; or pass format=...")
    _check_format("write", fmt)
    if FORMATS[fmt][1] is None:
        writable = [name for name, entry in FORMATS.items() if entry[1] is not None]
        raise ValueError(f"fitkit.io.write(format={fmt!r}): the {fmt} format is read only; write one of {writable}")
    if fmt == "csv" and path.suffix.lower() == ".tsv":
        options.setdefault("delimiter", "\t")
    return _call("write", fmt, FORMATS[fmt][1], (path, samples), options)


def read_samples(data, *, rgb: bool = False, like=None):
    """Samples from a file (any format ``fitkit.io.read`` knows); ``rgb`` converts spectral data to RGB.

    A file that is RGB already (an RGL ``rgb`` table, an ASTM file with R, G, B columns) reads
    the same with or without ``rgb``; a file with other channels and no spectral→RGB
    conversion (one ALTA output, a CSV) is an error naming the file and its channels.
    ``like``: a model the samples will be compared with; when its channels are ``r, g, b`` and
    the file is spectral, the samples are converted as the model's were (``fitkit fit --rgb``
    is remembered by the model it wrote).
    """
    fmt = detect_format(data)  # once: the file's head is read one time
    converts = "rgb" in inspect.signature(FORMATS[fmt][0]).parameters
    if not rgb and like is not None and converts and tuple(getattr(like, "channels", ())) == ("r", "g", "b"):
        rgb = True
    if rgb and converts:
        return read(data, format=fmt, rgb=True)
    samples = read(data, format=fmt)
    if rgb and tuple(samples.channels) != ("r", "g", "b"):
        raise ValueError(f"{data}: --rgb converts spectral data to RGB; this {fmt} file holds "
                         f"channels {list(samples.channels)}, which are not wavelengths (leave out --rgb)")
    return samples
