"""EXR lookup tables with named channels (OpenEXR 3 Python bindings).

A *table* is a dict of equally shaped columns: 1-D arrays (length K, stored as a
K × 1 image: width K, height 1) or 2-D arrays (H, W) stored as H rows of W pixels.
Each column is one EXR channel, named by its key. Pixels are float32 (lossless: the
round trip is bit-exact) or half. ZIP compression (lossless).

Private header attributes (``fitkit.table.*``) keep the column order and the
dimensionality, so :func:`read_exr_table` gives back exactly what was written; user
attributes are strings stored verbatim.

References
----------
OpenEXR file layout, https://openexr.com/en/latest/OpenEXRFileLayout.html;
the OpenEXR Python API (``OpenEXR.File(header, channels)``), openexr.com.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import pathlib
import sys

import numpy as np

from .._atomic import OutputError, atomic_path
from .._lobes import AbstractLobe
from .._validate import validate_method
from ._dialect import as_model

_MAGIC = b"\x76\x2f\x31\x01"
_MAX_PIXELS = 1 << 28  # per file, all channels: refuse absurd headers before allocating
_PIXEL_TYPES = {"float32": np.float32, "half": np.float16}
_HALF_MAX = 65504.0
_KEY_COLUMNS = "fitkit.table.columns"
_KEY_NDIM = "fitkit.table.ndim"
_KEY_VERSION = "fitkit.table.version"
_STANDARD = frozenset({
    "channels", "compression", "dataWindow", "displayWindow", "lineOrder", "pixelAspectRatio",
    "screenWindowCenter", "screenWindowWidth", "type", "tiles", "name", "version", "chunkCount",
    "maxSamplesPerPixel",
})


@contextlib.contextmanager
def _silenced():
    """File descriptors 1 and 2 to /dev/null: the OpenEXR library prints its own diagnostics of a damaged
    file there, and the caller reports the failure in one line."""
    sys.stdout.flush()
    sys.stderr.flush()
    saved = [os.dup(1), os.dup(2)]
    null = os.open(os.devnull, os.O_WRONLY)
    try:
        os.dup2(null, 1)
        os.dup2(null, 2)
        yield
    finally:
        os.dup2(saved[0], 1)
        os.dup2(saved[1], 2)
        for fd in saved + [null]:
            os.close(fd)


def write_exr_table(path, columns: dict, *, pixel_type: str = "float32", attributes: dict | None = None):
    """Write named columns as channels of a single-part scanline EXR, atomically.

    Parameters
    ----------
    path : path-like
        Target file (``.exr``); written through a temporary file and renamed.
    columns : dict[str, array]
        Channel name → 1-D (K,) or 2-D (H, W) array; all the same shape.
    pixel_type : {"float32", "half"}
        float32 round-trips bit-exactly; half raises if a finite value overflows it.
    attributes : dict[str, str], optional
        Extra string header attributes, stored verbatim.

    Returns
    -------
    pathlib.Path
    """
    import OpenEXR

    path = pathlib.Path(path)
    validate_method(pixel_type, _PIXEL_TYPES, "write_exr_table", "pixel_type")
    dtype = _PIXEL_TYPES[pixel_type]
    if not isinstance(columns, dict) or not columns:
        raise ValueError("write_exr_table(columns=...) must be a non-empty dict of name → array")
    shape = None
    channels = {}
    for key, col in columns.items():
        if not isinstance(key, str) or not key or any(ord(ch) < 32 for ch in key):
            raise ValueError(f"write_exr_table(columns=...): channel name {key!r} must be a non-empty printable str")
        arr = np.asarray(col, dtype=np.float64)
        if arr.ndim not in (1, 2) or arr.size == 0:
            raise ValueError(f"write_exr_table(columns[{key!r}]) must be a non-empty 1-D or 2-D array, got shape {arr.shape}")
        if shape is None:
            shape = arr.shape
        elif arr.shape != shape:
            raise ValueError(f"write_exr_table(columns[{key!r}]) has shape {arr.shape}; all columns must share {shape}")
        if dtype is np.float16 and np.any(np.isfinite(arr) & (np.abs(arr) > _HALF_MAX)):
            raise ValueError(f"write_exr_table(columns[{key!r}]) has values beyond the half range ±{_HALF_MAX}")
        img = np.asarray(col).astype(dtype)  # float32 input stays bit-exact
        channels[key] = np.ascontiguousarray(img.reshape(1, -1) if arr.ndim == 1 else img)
    header = {
        "compression": OpenEXR.ZIP_COMPRESSION,
        "type": OpenEXR.scanlineimage,
        _KEY_VERSION: "1",
        _KEY_COLUMNS: json.dumps(list(columns)),
        _KEY_NDIM: str(len(shape)),
    }
    for key, value in (attributes or {}).items():
        if not isinstance(key, str) or not isinstance(value, str):
            raise ValueError(f"write_exr_table(attributes=...) must map str → str, got {key!r}: {type(value).__name__}")
        if key in _STANDARD or key.startswith("fitkit.table."):
            raise ValueError(f"write_exr_table(attributes=...): {key!r} is a reserved EXR/fitkit header name")
        header[key] = value
    expected = {k: v.copy() for k, v in channels.items()}  # OpenEXR.File(header, channels) turns the values into Channels

    def verify(tmp):
        # OpenEXR's write returns normally when the disk fills up (the file is cut short): read it back
        try:
            with _silenced():
                f = OpenEXR.File(str(tmp), separate_channels=True)
                back = {name: np.asarray(ch.pixels) for name, ch in f.channels().items()}
        except Exception as err:  # noqa: BLE001 - whatever the binding raises, the file is not the one written
            raise OutputError(path, f"the written EXR does not read back ({str(err).splitlines()[0]}; a full disk?); "
                                    "the previous file is unchanged") from err
        if set(back) != set(expected) or not all(np.array_equal(back[k], expected[k], equal_nan=True) for k in expected):
            raise OutputError(path, "the written EXR does not read back the values written (a full disk?); "
                                    "the previous file is unchanged")

    with atomic_path(path, suffix=".exr", verify=verify) as tmp:
        OpenEXR.File(header, channels).write(str(tmp))
    return path


def _header(path):
    """(header, width, height) of a single-part scanline EXR, read without its pixels; ValueError naming the file."""
    import OpenEXR

    path = pathlib.Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such file")
    with open(path, "rb") as fh:
        magic = fh.read(4)
    if magic != _MAGIC:
        raise ValueError(f"{path}: not an OpenEXR file (magic bytes {magic!r} at offset 0, expected {_MAGIC!r})")
    try:
        with _silenced():
            head = OpenEXR.File(str(path), separate_channels=True, header_only=True)
    except RuntimeError as err:
        raise ValueError(f"{path}: unreadable or truncated OpenEXR file ({err})") from err
    if len(head.parts) != 1:
        raise ValueError(f"{path}: expected a single-part EXR, found {len(head.parts)} parts")
    header = head.header()
    if header.get("type") != OpenEXR.scanlineimage:
        raise ValueError(f"{path}: expected a scanline EXR, found storage type {header.get('type')}")
    lo, hi = header["dataWindow"]
    return header, int(hi[0] - lo[0] + 1), int(hi[1] - lo[1] + 1)


def read_exr_header(path):
    """(height, width, channel names) of a single-part scanline EXR from its header alone (no pixels read).

    Raises ValueError naming the file as :func:`read_exr_table` does; the caller checks the size it
    expects before any pixel is allocated.
    """
    header, width, height = _header(path)
    return height, width, tuple(sorted(str(ch.name) for ch in header["channels"]))


def read_exr_table(path):
    """Read an EXR table: returns (columns, attributes).

    Columns are float32 or float16 NumPy arrays, 1-D for tables written from 1-D
    columns, else (H, W); in the written order for fitkit tables, else by name.
    ``attributes`` holds the string header attributes (not fitkit's private ones).

    Raises
    ------
    ValueError
        Naming the file, when it is not an EXR, is truncated or corrupt, is
        multi-part, tiled or deep, or holds non-float channels.
    FileNotFoundError
        When ``path`` does not exist.
    """
    import OpenEXR

    path = pathlib.Path(path)
    header, width, height = _header(path)
    n_chan = len(header["channels"])
    if width <= 0 or height <= 0 or width * height * n_chan > _MAX_PIXELS:
        raise ValueError(f"{path}: data window {width}×{height} × {n_chan} channels is empty or too large")
    try:
        f = OpenEXR.File(str(path), separate_channels=True)
        raw = {name: np.asarray(ch.pixels) for name, ch in f.channels().items()}
    except RuntimeError as err:
        raise ValueError(f"{path}: unreadable or truncated OpenEXR file ({err})") from err
    for name, arr in raw.items():
        if arr.dtype not in (np.float32, np.float16) or arr.shape != (height, width):
            raise ValueError(f"{path}: channel {name!r} is {arr.dtype} {arr.shape}; expected float ({height}, {width})")
    order = sorted(raw)
    ndim = 2
    if _KEY_COLUMNS in header:
        try:
            order = json.loads(header[_KEY_COLUMNS])
            ndim = int(header.get(_KEY_NDIM, "2"))
        except (ValueError, TypeError) as err:
            raise ValueError(f"{path}: malformed header attribute {_KEY_COLUMNS!r} or {_KEY_NDIM!r}") from err
        if not isinstance(order, list) or sorted(order) != sorted(raw) or ndim not in (1, 2):
            raise ValueError(f"{path}: header {_KEY_COLUMNS!r} lists {order!r}, the file holds {sorted(raw)}")
    if ndim == 1 and height != 1:
        raise ValueError(f"{path}: a 1-D table must be 1 pixel high, found {height}")
    columns = {name: (raw[name][0] if ndim == 1 else raw[name]) for name in order}
    attributes = {k: v for k, v in header.items()
                  if isinstance(v, str) and k not in _STANDARD and not k.startswith("fitkit.table.")}
    return columns, attributes


def _lobe_params(lobe: AbstractLobe, prefix: str, columns: dict, spec: dict):
    """Flatten a lobe's numeric fields into ``columns`` (prefix.field) and its structure into ``spec``."""
    spec["type"] = type(lobe).__name__
    for f in dataclasses.fields(lobe):
        v = getattr(lobe, f.name)
        if isinstance(v, AbstractLobe):
            spec[f.name] = {}
            _lobe_params(v, f"{prefix}.{f.name}", columns, spec[f.name])
        elif isinstance(v, str | bool):
            spec[f.name] = v
        elif isinstance(v, int):
            spec[f.name] = v
            columns[f"{prefix}.{f.name}"] = np.atleast_1d(np.float64(v))
        else:
            columns[f"{prefix}.{f.name}"] = np.atleast_1d(np.asarray(v, dtype=np.float64))


def write_model_exr(model, path, *, pixel_type: str = "float32", unphysical: str | None = None):
    """Write a model's coefficients as one EXR table (layout in docs/export.md).

    Channels: ``weight.<channel>`` (length L, the per-lobe weights of each colour
    channel) and ``lobe<l>.<field>`` for every numeric lobe parameter (``lobe1.n``,
    ``lobe2.coeffs``, nested lobes as ``lobe3.lobe.alpha``). The image is 1 pixel high
    and K pixels wide, K the longest column; shorter columns are zero-padded and their
    true lengths are in the ``fitkit.model`` attribute (JSON: lobe structure, channel
    names, lengths). :func:`read_model_exr` trims them back.
    """
    model = as_model(model)
    columns: dict = {}
    weights = np.asarray(model.weights, dtype=np.float64)
    for c, ch in enumerate(model.channels):
        columns[f"weight.{ch}"] = weights[:, c]
    lobes = []
    for l, lobe in enumerate(model.lobes):
        spec: dict = {}
        _lobe_params(lobe, f"lobe{l}", columns, spec)
        lobes.append(spec)
    lengths = {k: int(v.size) for k, v in columns.items()}
    width = max(lengths.values())
    padded = {k: np.pad(v, (0, width - v.size)) for k, v in columns.items()}
    layout = {"version": 1, "channels": list(model.channels), "lobes": lobes, "lengths": lengths}
    attributes = {"fitkit.model": json.dumps(layout)}
    if unphysical is not None:  # exported with allow_unphysical: the reason travels with the table
        attributes["fitkit.unphysical"] = str(unphysical)
    return write_exr_table(path, padded, pixel_type=pixel_type, attributes=attributes)


def read_model_exr(path):
    """Read a table written by :func:`write_model_exr`: returns (columns trimmed to length, layout dict)."""
    columns, attributes = read_exr_table(path)
    path = pathlib.Path(path)
    if "fitkit.model" not in attributes:
        raise ValueError(f"{path}: not a fitkit model table (no 'fitkit.model' header attribute)")
    try:
        layout = json.loads(attributes["fitkit.model"])
        lengths = layout["lengths"]
        out = {k: columns[k][: int(lengths[k])] for k in lengths}
    except (ValueError, KeyError, TypeError) as err:
        raise ValueError(f"{path}: malformed 'fitkit.model' header attribute ({err})") from err
    return out, layout
