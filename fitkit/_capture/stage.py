"""A capture staged for tiled fitting: its images stacked once into memory-mapped arrays on disk.

The OpenEXR binding reads whole images; a tile of texels needs one small window of every image. Reading
each image once into ``values.npy`` (K, H, W, C) float32, memory-mapped, bounds the memory of the fit by
one image and one tile, whatever the texture size (a 1024² capture of 64 RGB images: 805 MB on disk).
The stage is kept in the fit's output folder and reused by a resumed run when the manifest and every
file it names are unchanged (sizes and modification times).

:func:`tile_arrays` turns a window into a batch of per-texel samples: directions turned into each
texel's frame when the capture has a normal map (the orthonormal basis of Duff et al. 2017, "Building an
orthonormal basis, revisited", JCGT 6(1)); ``radiance`` pixels divided by cos θi; a sample that is
saturated, not finite, or below a texel's horizon gets weight 0; negative values (noise after dark
subtraction) are clamped to 0, as ``Samples`` does by default.
"""

from __future__ import annotations

import dataclasses
import hashlib
import json
import os
import pathlib

import numpy as np

from .._atomic import write_text
from .._geometry import orthonormal_basis
from ..io._capture import Capture

STAGE_VERSION = 1


@dataclasses.dataclass(frozen=True)
class Stage:
    """The staged arrays (memory-mapped, read-only) and what was found while staging."""

    values: np.ndarray  # (K, H, W, C) float32: pixel · scale; NaN where saturated or not finite
    wi: np.ndarray  # (K, 3) float64, or (K, H, W, 3) float32 for per-texel directions
    wo: np.ndarray
    mask: np.ndarray  # (H, W) bool
    normals: np.ndarray | None  # (H, W, 3) float32
    n_saturated: int
    n_nonfinite: int


def capture_digest(capture: Capture) -> str:
    """A digest of the manifest and every file it names (size, modification time): a changed capture is
    staged again, and a resumed fit of another capture is refused."""
    h = hashlib.sha256(capture.path.read_bytes())
    files = [capture.mask, capture.normals] + [f for im in capture.images for f in (im.file, im.directions)]
    for f in files:
        if f is not None:
            st = f.stat()
            h.update(f"{f.name}:{st.st_size}:{st.st_mtime_ns};".encode())
    return h.hexdigest()[:32]


def _open(path, shape, dtype):
    try:
        a = np.load(path, mmap_mode="r", allow_pickle=False)
    except (OSError, ValueError):
        return None
    return a if a.shape == tuple(shape) and a.dtype == dtype else None


def _load_stage(folder: pathlib.Path, capture: Capture, digest: str):
    try:
        meta = json.loads((folder / "stage.json").read_text(encoding="utf-8"))
    except (OSError, ValueError):
        return None
    if not isinstance(meta, dict) or meta.get("digest") != digest or meta.get("version") != STAGE_VERSION:
        return None
    K, H, W, C = capture.n_configs, capture.height, capture.width, len(capture.channels)
    values = _open(folder / "values.npy", (K, H, W, C), np.float32)
    mask = _open(folder / "mask.npy", (H, W), np.bool_)
    if values is None or mask is None:
        return None
    if capture.distant:
        wi = np.array([im.wi for im in capture.images])
        wo = np.array([im.wo for im in capture.images])
    else:
        d = _open(folder / "directions.npy", (K, H, W, 6), np.float32)
        if d is None:
            return None
        wi, wo = d[..., :3], d[..., 3:]
    normals = None
    if capture.normals is not None:
        normals = _open(folder / "normals.npy", (H, W, 3), np.float32)
        if normals is None:
            return None
    return Stage(values, wi, wo, mask, normals, int(meta.get("n_saturated", 0)), int(meta.get("n_nonfinite", 0)))


def _write_npy(path: pathlib.Path, shape, dtype, fill):
    """A .npy file filled by ``fill(memmap)``, under a temporary name until complete."""
    tmp = path.with_name(f".{path.name}.{os.getpid()}.tmp")
    try:
        a = np.lib.format.open_memmap(tmp, mode="w+", dtype=dtype, shape=tuple(shape))
        fill(a)
        a.flush()
        del a
        os.replace(tmp, path)
    finally:
        if tmp.exists():
            tmp.unlink()


def stage_capture(capture: Capture, folder, progress=None, *, create: bool = True) -> Stage:
    """Stage ``capture`` in ``folder`` (created), or reuse the stage already there; ``progress(k, K)`` per image.

    ``create=False`` (a tile's worker) only opens the stage: a capture changed since it was staged is an error
    there, never a second writer in the folder.
    """
    folder = pathlib.Path(folder)
    digest = capture_digest(capture)
    found = _load_stage(folder, capture, digest)
    if found is not None:
        return found
    if not create:
        raise ValueError(f"{folder}: the staged capture is missing or no longer matches {capture.path} (changed "
                         "during the run?); run fit_capture again")
    folder.mkdir(parents=True, exist_ok=True)
    (folder / "stage.json").unlink(missing_ok=True)
    K, H, W, C = capture.n_configs, capture.height, capture.width, len(capture.channels)
    counts = {"saturated": 0, "nonfinite": 0}

    def fill_values(a):
        for k, im in enumerate(capture.images):
            img = capture.image(k)
            bad = ~np.all(np.isfinite(img), axis=-1)
            counts["nonfinite"] += int(bad.sum())
            if capture.saturation is not None:
                sat = np.any(img >= capture.saturation, axis=-1) & ~bad
                counts["saturated"] += int(sat.sum())
                bad |= sat
            img = img * np.float32(im.scale)
            img[bad] = np.nan
            a[k] = img
            if progress is not None:
                progress(k + 1, K)

    _write_npy(folder / "values.npy", (K, H, W, C), np.float32, fill_values)
    _write_npy(folder / "mask.npy", (H, W), np.bool_, lambda a: a.__setitem__(slice(None), capture.mask_map()))
    if not capture.distant:
        def fill_dirs(a):
            for k in range(K):
                wi, wo = capture.directions(k)
                a[k] = np.concatenate([np.broadcast_to(wi, (H, W, 3)), np.broadcast_to(wo, (H, W, 3))], axis=-1)
        _write_npy(folder / "directions.npy", (K, H, W, 6), np.float32, fill_dirs)
    if capture.normals is not None:
        _write_npy(folder / "normals.npy", (H, W, 3), np.float32,
                   lambda a: a.__setitem__(slice(None), capture.normal_map()))
    write_text(folder / "stage.json", json.dumps({"version": STAGE_VERSION, "digest": digest,
                                                  "n_saturated": counts["saturated"],
                                                  "n_nonfinite": counts["nonfinite"]}))
    found = _load_stage(folder, capture, digest)
    assert found is not None
    return found


def _local(d, n, b1, b2):
    return np.stack([np.sum(d * b1, -1), np.sum(d * b2, -1), np.sum(d * n, -1)], axis=-1)


def tile_arrays(stage: Stage, capture: Capture, y0: int, y1: int, x0: int, x1: int):
    """The unmasked texels of a window as a batch: (texel index in the window (T,), wi, wo (T, K, 3),
    values (T, K, C) BRDF in 1/sr, weights (T, K), negatives clamped) — float64."""
    inside = np.asarray(stage.mask[y0:y1, x0:x1]).reshape(-1)
    index = np.flatnonzero(inside)
    h, w = y1 - y0, x1 - x0
    K = capture.n_configs
    v = np.asarray(stage.values[:, y0:y1, x0:x1, :], np.float64).reshape(K, h * w, -1)[:, index]
    v = np.moveaxis(v, 0, 1)  # (T, K, C)
    T = index.size
    if stage.wi.ndim == 2:
        wi = np.broadcast_to(stage.wi, (T, K, 3)).astype(np.float64)
        wo = np.broadcast_to(stage.wo, (T, K, 3)).astype(np.float64)
    else:
        wi = np.moveaxis(np.asarray(stage.wi[:, y0:y1, x0:x1], np.float64).reshape(K, h * w, 3)[:, index], 0, 1)
        wo = np.moveaxis(np.asarray(stage.wo[:, y0:y1, x0:x1], np.float64).reshape(K, h * w, 3)[:, index], 0, 1)
        wi = wi / np.linalg.norm(wi, axis=-1, keepdims=True)
        wo = wo / np.linalg.norm(wo, axis=-1, keepdims=True)
    if stage.normals is not None:
        n = np.asarray(stage.normals[y0:y1, x0:x1], np.float64).reshape(h * w, 3)[index][:, None, :]
        b1, b2 = orthonormal_basis(n, np)
        wi, wo = _local(wi, n, b1, b2), _local(wo, n, b1, b2)
    ok = np.all(np.isfinite(v), axis=-1) & (wi[..., 2] > 1e-6) & (wo[..., 2] > 1e-6)
    if capture.values == "radiance":
        v = v / np.where(ok, wi[..., 2], 1.0)[..., None]
    up = np.array([0.0, 0.0, 1.0])
    wi = np.where(ok[..., None], wi, up)
    wo = np.where(ok[..., None], wo, up)
    v = np.where(ok[..., None], np.maximum(v, 0.0), 0.0)
    return index, wi, wo, v, ok.astype(np.float64)
