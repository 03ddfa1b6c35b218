"""Tone mapping and image-difference metrics between renders (NumPy, outside jit).

:func:`image_difference` compares two linear-RGB renders as a viewer would see them:
exposure, a tone-mapping operator (:data:`TONEMAPS`), then

* SSIM (Wang et al. 2004) with scikit-image's ``structural_similarity`` on the
  sRGB-encoded images (IEC 61966-2-1 transfer function), ``channel_axis=-1``,
  ``data_range=1``, averaged over the mask;
* CIEDE2000 colour differences (Sharma, Wu & Dalal 2005) with colour-science:
  display-linear sRGB → XYZ (``colour.RGB_to_XYZ``) → CIELAB (D65 white) →
  ``colour.delta_E(..., method="CIE 2000")``; mean, 95th percentile and maximum over the mask.

References
----------
Wang, Z., Bovik, A. C., Sheikh, H. R. & Simoncelli, E. P. (2004). Image quality
assessment: from error visibility to structural similarity. IEEE TIP 13(4).
Sharma, G., Wu, W. & Dalal, E. N. (2005). The CIEDE2000 color-difference formula:
implementation notes, supplementary test data, and mathematical observations. CRA 30(1).
Reinhard, E. et al. (2002). Photographic tone reproduction for digital images, eq. 4.
"""

from __future__ import annotations

import numpy as np

from .._validate import validate_method

__all__ = ["TONEMAPS", "tonemap", "to_srgb8", "image_difference", "delta_e_map"]

_WHITE = 4.0  # extended Reinhard white point: radiance × exposure of 4 maps to display 1


def tonemap_clip(x):
    """Clip display-linear values to [0, 1]."""
    return np.clip(x, 0.0, 1.0)


def tonemap_reinhard2002(x, white: float = _WHITE):
    """Extended Reinhard operator x (1 + x/w²)/(1 + x) (Reinhard et al. 2002, eq. 4), per channel."""
    x = np.clip(x, 0.0, None)
    return np.clip(x * (1.0 + x / white**2) / (1.0 + x), 0.0, 1.0)


TONEMAPS = {"clip": tonemap_clip, "reinhard": tonemap_reinhard2002}
"""Tone-mapping operators: name → function(display-linear array) → [0, 1]."""


def tonemap(image, exposure: float = 1.0, method: str = "reinhard") -> np.ndarray:
    """Display-linear RGB in [0, 1]: ``method(exposure × image)``."""
    validate_method(method, TONEMAPS, "tonemap", "method")
    if not np.isfinite(exposure) or exposure <= 0:
        raise ValueError(f"tonemap(exposure={exposure!r}) must be a positive number")
    return TONEMAPS[method](np.asarray(image, dtype=float) * exposure)


def _encode(x):
    """sRGB transfer function (IEC 61966-2-1)."""
    return np.where(x <= 0.0031308, 12.92 * x, 1.055 * np.power(np.clip(x, 0.0031308, None), 1 / 2.4) - 0.055)


def to_srgb8(image, exposure: float = 1.0, method: str = "reinhard", alpha=None) -> np.ndarray:
    """8-bit sRGB (H, W, 3) or RGBA (H, W, 4) when ``alpha`` (H, W) is given, for PNGs."""
    rgb = np.round(_encode(tonemap(image, exposure, method)) * 255.0).astype(np.uint8)
    if alpha is None:
        return rgb
    a = (np.asarray(alpha, dtype=float) * 255.0).round().astype(np.uint8)
    return np.concatenate([rgb, a[..., None]], axis=-1)


def _check(name, x):
    x = np.asarray(x, dtype=float)
    if x.ndim != 3 or x.shape[-1] != 3:
        raise ValueError(f"image_difference({name}=...) must be a linear RGB image (H, W, 3), got shape {x.shape}")
    if not np.all(np.isfinite(x)):
        raise ValueError(f"image_difference({name}=...) contains non-finite values")
    return x


def image_difference(a, b, mask=None, exposure: float = 1.0, *, tonemap_method: str = "reinhard") -> dict:
    """SSIM and CIEDE2000 between two linear-RGB renders after exposure and tone mapping.

    Parameters
    ----------
    a, b : array (H, W, 3)
        Linear sRGB radiance (for example :func:`fitkit.render_sphere` outputs).
    mask : array (H, W) of bool, optional
        Pixels to compare (the sphere, or the pixels the data cover). Default: all.
    exposure : float
        Scale applied before tone mapping (a scene's ``exposure``).
    tonemap_method : {"reinhard", "clip"}

    Returns
    -------
    dict
        ``ssim`` (1 for identical images), ``delta_e_mean``, ``delta_e_p95``,
        ``delta_e_max`` (0 for identical images), ``n_pixels``.

    Examples
    --------
    >>> import numpy as np
    >>> img = np.full((16, 16, 3), 0.3)
    >>> d = image_difference(img, img)
    >>> d["ssim"], d["delta_e_mean"]
    (1.0, 0.0)
    """
    import colour
    from skimage.metrics import structural_similarity

    a, b = _check("a", a), _check("b", b)
    if a.shape != b.shape:
        raise ValueError(f"image_difference: images differ in shape, {a.shape} vs {b.shape}")
    if mask is None:
        mask = np.ones(a.shape[:2], dtype=bool)
    mask = np.asarray(mask, dtype=bool)
    if mask.shape != a.shape[:2]:
        raise ValueError(f"image_difference(mask=...) must have shape {a.shape[:2]}, got {mask.shape}")
    n = int(mask.sum())
    if n == 0:
        nan = float("nan")
        return {"ssim": nan, "delta_e_mean": nan, "delta_e_p95": nan, "delta_e_max": nan, "n_pixels": 0}
    da = tonemap(a, exposure, tonemap_method) * mask[..., None]
    db = tonemap(b, exposure, tonemap_method) * mask[..., None]
    win = min(7, min(a.shape[:2]) // 2 * 2 - 1)
    if win < 3:
        raise ValueError(f"image_difference: images of shape {a.shape[:2]} are too small for SSIM (need ≥ 3 × 3)")
    _, smap = structural_similarity(_encode(da), _encode(db), channel_axis=-1, data_range=1.0, win_size=win,
                                    full=True)
    ssim = float(np.mean(smap.mean(axis=-1)[mask]))
    with np.errstate(all="ignore"):
        lab = [colour.XYZ_to_Lab(colour.RGB_to_XYZ(x[mask], "sRGB", apply_cctf_decoding=False),
                                 colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"])
               for x in (da, db)]
    de = np.asarray(colour.delta_E(lab[0], lab[1], method="CIE 2000"), dtype=float)
    return {"ssim": ssim, "delta_e_mean": float(de.mean()), "delta_e_p95": float(np.percentile(de, 95)),
            "delta_e_max": float(de.max()), "n_pixels": n}


def delta_e_map(a, b, exposure: float = 1.0, *, tonemap_method: str = "reinhard") -> np.ndarray:
    """Per-pixel CIEDE2000 (H, W) between two linear-RGB images, as in :func:`image_difference`."""
    import colour

    a, b = _check("a", a), _check("b", b)
    if a.shape != b.shape:
        raise ValueError(f"delta_e_map: images differ in shape, {a.shape} vs {b.shape}")
    white = colour.CCS_ILLUMINANTS["CIE 1931 2 Degree Standard Observer"]["D65"]
    lab = [colour.XYZ_to_Lab(colour.RGB_to_XYZ(tonemap(x, exposure, tonemap_method), "sRGB",
                                               apply_cctf_decoding=False), white) for x in (a, b)]
    return np.asarray(colour.delta_E(lab[0], lab[1], method="CIE 2000"), dtype=float)
