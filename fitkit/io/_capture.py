"""Spatially varying captures: a JSON manifest listing linear EXR images, one per light/view configuration.

A capture measures every texel of a flat sample under K configurations (a dome of lights × views, a
handheld flash): :func:`read_capture` checks the manifest and every image's header (format, size,
channels) before any pixel is read, and returns a :class:`Capture` whose images are read one at a time
(:meth:`Capture.image`, :meth:`Capture.directions`). ``fitkit.fit_capture`` fits one model per texel.

The manifest (docs/formats.md, "Spatially varying captures")::

    {"format": "fitkit-capture", "version": 1, "width": W, "height": H, "channels": ["R", "G", "B"],
     "values": "radiance" | "brdf", "saturation": 4.0, "mask": "mask.exr", "normals": "normals.exr",
     "images": [{"file": "img_000.exr", "wi": [x, y, z], "wo": [x, y, z], "scale": 1.0},
                {"file": "img_001.exr", "directions": "dir_001.exr", "scale": 1.0}, ...]}

``values``: ``"radiance"`` — a pixel is f(wi, wo) cos θi / scale (the image of a distant light of unit
irradiance); ``"brdf"`` — f / scale. Directions are unit vectors in the capture's frame (z = the
sample's mean normal, pointing away from it); a ``normals`` map (channels ``N.X N.Y N.Z``) gives each
texel's own normal, into whose frame the directions are turned. Per-texel direction maps (channels
``wi.X wi.Y wi.Z wo.X wo.Y wo.Z``) serve near-field rigs. Row 0 of an image is its top row.

The manifest and its images are untrusted: the manifest's size, every field's type and range, the
image count and texture size are checked before anything is allocated; file names must stay inside the
capture's folder (no absolute paths, no ``..``, no links out); each EXR's header must show the
manifest's size and channels. Every error is one line naming the file and the field.
"""

from __future__ import annotations

import dataclasses
import json
import math
import pathlib

import numpy as np

from ..export._exr import read_exr_header, read_exr_table
from ._errors import FormatError

FORMAT = "fitkit-capture"
VERSION = 1
#: limits checked before anything is allocated
MAX_MANIFEST_BYTES = 16 << 20
MAX_SIDE = 16384
MAX_TEXELS = 1 << 26  # an 8K × 8K texture
MAX_IMAGES = 1024
MAX_CHANNELS = 16
VALUES = ("radiance", "brdf")
DIRECTION_CHANNELS = ("wi.X", "wi.Y", "wi.Z", "wo.X", "wo.Y", "wo.Z")
NORMAL_CHANNELS = ("N.X", "N.Y", "N.Z")
MASK_CHANNEL = "Y"
_KEYS = {"format", "version", "width", "height", "channels", "values", "saturation", "mask", "normals", "images",
         "name", "notes"}
_IMAGE_KEYS = {"file", "wi", "wo", "directions", "scale"}


@dataclasses.dataclass(frozen=True)
class CaptureImage:
    """One configuration: its image, its directions (one pair, or a per-texel map file) and its scale."""

    file: pathlib.Path
    wi: tuple | None
    wo: tuple | None
    directions: pathlib.Path | None
    scale: float


@dataclasses.dataclass(frozen=True)
class Capture:
    """A checked capture manifest (:func:`read_capture`); images are read on demand, one at a time."""

    path: pathlib.Path
    width: int
    height: int
    channels: tuple
    values: str
    saturation: float | None
    mask: pathlib.Path | None
    normals: pathlib.Path | None
    images: tuple

    @property
    def n_configs(self) -> int:
        return len(self.images)

    @property
    def distant(self) -> bool:
        """One direction pair per image (no per-texel direction maps)."""
        return all(im.directions is None for im in self.images)

    def _pixels(self, file, names, field):
        columns, _ = read_exr_table(file)
        missing = [n for n in names if n not in columns]
        if missing:  # checked at read_capture; the file may have changed since
            raise FormatError(file, field, f"channels {list(names)}", f"no channel {missing[0]!r}")
        out = np.stack([np.asarray(columns[n], np.float32) for n in names], axis=-1)
        if out.shape[:2] != (self.height, self.width):
            raise FormatError(file, field, f"{self.width}×{self.height} pixels", f"{out.shape[1]}×{out.shape[0]}")
        return out

    def image(self, k: int) -> np.ndarray:
        """Image k as (H, W, C) float32, in the file's units (before ``scale``)."""
        return self._pixels(self.images[k].file, self.channels, f"images[{k}]")

    def directions(self, k: int):
        """(wi, wo) of image k: (3,) float64 vectors, or (H, W, 3) float32 maps for a per-texel image."""
        im = self.images[k]
        if im.directions is None:
            return np.asarray(im.wi), np.asarray(im.wo)
        d = self._pixels(im.directions, DIRECTION_CHANNELS, f"images[{k}].directions")
        return d[..., :3], d[..., 3:]

    def mask_map(self) -> np.ndarray:
        """(H, W) bool: the texels to fit (all when the manifest has no mask)."""
        if self.mask is None:
            return np.ones((self.height, self.width), bool)
        return self._pixels(self.mask, (MASK_CHANNEL,), "mask")[..., 0] > 0.5

    def normal_map(self):
        """(H, W, 3) float32 unit normals, or None."""
        if self.normals is None:
            return None
        n = self._pixels(self.normals, NORMAL_CHANNELS, "normals").astype(np.float64)
        length = np.linalg.norm(n, axis=-1, keepdims=True)
        bad = ~np.isfinite(length[..., 0]) | (np.abs(length[..., 0] - 1) > 1e-2) | (n[..., 2] <= 0)
        if bad.any():
            y, x = np.argwhere(bad)[0]
            raise FormatError(self.normals, f"normals, texel (x={x}, y={y})",
                              "a unit normal with N.Z > 0 (within 1 % of length 1)", f"{n[y, x].tolist()}")
        return (n / length).astype(np.float32)


def _fail(path, field, expected, found):
    return FormatError(path, f"field {field!r}", expected, found)


def _integer(path, doc, field, lo, hi):
    v = doc.get(field)
    if isinstance(v, bool) or not isinstance(v, int) or not lo <= v <= hi:
        raise _fail(path, field, f"an integer in {lo} … {hi}", repr(v)[:60])
    return v


def _number(path, field, v, positive=True):
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or (positive and v <= 0):
        raise _fail(path, field, "a finite number > 0" if positive else "a finite number", repr(v)[:60])
    return float(v)


def _direction(path, field, v):
    if not isinstance(v, list) or len(v) != 3:
        raise _fail(path, field, "a list of 3 numbers (a unit vector in the capture's frame)", repr(v)[:60])
    d = np.array([_number(path, field, c, positive=False) for c in v])
    length = float(np.linalg.norm(d))
    if abs(length - 1) > 1e-3:
        raise _fail(path, field, "a unit vector (length within 1e-3 of 1)", f"length {length:.6g}")
    if d[2] <= 0:
        raise _fail(path, field, "a direction above the surface (z > 0)", f"z = {d[2]:.6g}")
    return tuple((d / length).tolist())


def _member(path, folder: pathlib.Path, field, v):
    """A file named by the manifest, inside the capture's folder."""
    if not isinstance(v, str) or not v or len(v) > 4096 or "\x00" in v:
        raise _fail(path, field, "a file name relative to the manifest's folder", repr(v)[:60])
    rel = pathlib.PurePosixPath(v.replace("\\", "/"))
    if rel.is_absolute() or ".." in rel.parts or (rel.parts and ":" in rel.parts[0]):
        raise _fail(path, field, "a file inside the capture's folder (no absolute path, no '..')", repr(v))
    file = folder / pathlib.Path(*rel.parts)
    try:
        inside = file.resolve().is_relative_to(folder.resolve())
    except OSError:
        inside = False
    if not inside:
        raise _fail(path, field, "a file inside the capture's folder", f"{v!r}, a link leading out of it")
    if not file.is_file():
        raise _fail(path, field, "an existing EXR file", f"{v!r}: no such file")
    return file


def _check_exr(path, field, file, width, height, names):
    try:
        h, w, channels = read_exr_header(file)
    except ValueError as err:
        raise _fail(path, field, "a readable single-part scanline OpenEXR image", str(err)) from None
    if (w, h) != (width, height):
        raise _fail(path, field, f"a {width}×{height} image (the manifest's width × height)", f"{file.name}: {w}×{h}")
    missing = [n for n in names if n not in channels]
    if missing:
        raise _fail(path, field, f"channels {list(names)}", f"{file.name} has {list(channels)}")


def read_capture(path) -> Capture:
    """Read and check a capture manifest (module docstring); no pixel is read here.

    Raises
    ------
    FileNotFoundError
        No manifest at ``path``.
    FormatError (a ValueError)
        Naming the manifest and the field: not JSON, another format or version, a size or count past the
        limits, a file outside the folder or missing, an image of another size or without the channels.
    """
    path = pathlib.Path(path)
    if path.is_dir():
        path = path / "capture.json"
    if not path.is_file():
        raise FileNotFoundError(f"{path}: no such capture manifest")
    size = path.stat().st_size
    if size > MAX_MANIFEST_BYTES:
        raise FormatError(path, "file size", f"a manifest of at most {MAX_MANIFEST_BYTES} bytes", f"{size} bytes")
    try:
        doc = json.loads(path.read_bytes().decode("utf-8"))
    except (UnicodeDecodeError, json.JSONDecodeError) as err:
        raise FormatError(path, "content", "a JSON capture manifest", f"not JSON ({err})") from None
    if not isinstance(doc, dict):
        raise FormatError(path, "content", "a JSON object", type(doc).__name__)
    if doc.get("format") != FORMAT:
        raise _fail(path, "format", repr(FORMAT), repr(doc.get("format"))[:60])
    if doc.get("version") != VERSION:
        raise _fail(path, "version", str(VERSION), repr(doc.get("version"))[:60])
    unknown = sorted(set(doc) - _KEYS)
    if unknown:
        raise _fail(path, unknown[0], f"one of the manifest's fields {sorted(_KEYS)}", "an unknown field")
    width = _integer(path, doc, "width", 1, MAX_SIDE)
    height = _integer(path, doc, "height", 1, MAX_SIDE)
    if width * height > MAX_TEXELS:
        raise _fail(path, "width", f"at most {MAX_TEXELS} texels", f"{width}×{height}")
    channels = doc.get("channels")
    if (not isinstance(channels, list) or not 1 <= len(channels) <= MAX_CHANNELS
            or not all(isinstance(c, str) and c and c.isprintable() for c in channels) or len(set(channels)) != len(channels)):
        raise _fail(path, "channels", f"a list of 1 … {MAX_CHANNELS} distinct EXR channel names", repr(channels)[:60])
    values = doc.get("values", "radiance")
    if values not in VALUES:
        raise _fail(path, "values", " or ".join(map(repr, VALUES)), repr(values)[:60])
    saturation = None if doc.get("saturation") is None else _number(path, "saturation", doc["saturation"])
    folder = path.parent
    mask = normals = None
    if doc.get("mask") is not None:
        mask = _member(path, folder, "mask", doc["mask"])
        _check_exr(path, "mask", mask, width, height, (MASK_CHANNEL,))
    if doc.get("normals") is not None:
        normals = _member(path, folder, "normals", doc["normals"])
        _check_exr(path, "normals", normals, width, height, NORMAL_CHANNELS)
    entries = doc.get("images")
    if not isinstance(entries, list) or not 1 <= len(entries) <= MAX_IMAGES:
        raise _fail(path, "images", f"a list of 1 … {MAX_IMAGES} images", repr(entries)[:60])
    images = []
    for k, e in enumerate(entries):
        field = f"images[{k}]"
        if not isinstance(e, dict):
            raise _fail(path, field, "an object with file and wi/wo or directions", repr(e)[:60])
        unknown = sorted(set(e) - _IMAGE_KEYS)
        if unknown:
            raise _fail(path, f"{field}.{unknown[0]}", f"one of {sorted(_IMAGE_KEYS)}", "an unknown field")
        file = _member(path, folder, f"{field}.file", e.get("file"))
        _check_exr(path, f"{field}.file", file, width, height, channels)
        scale = _number(path, f"{field}.scale", e.get("scale", 1.0))
        if e.get("directions") is not None:
            if "wi" in e or "wo" in e:
                raise _fail(path, field, "either wi and wo or directions", "both")
            dirs = _member(path, folder, f"{field}.directions", e["directions"])
            _check_exr(path, f"{field}.directions", dirs, width, height, DIRECTION_CHANNELS)
            images.append(CaptureImage(file, None, None, dirs, scale))
        else:
            wi = _direction(path, f"{field}.wi", e.get("wi"))
            wo = _direction(path, f"{field}.wo", e.get("wo"))
            images.append(CaptureImage(file, wi, wo, None, scale))
    return Capture(path, width, height, tuple(channels), values, saturation, mask, normals, tuple(images))
