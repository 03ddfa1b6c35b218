"""Build fitkit/_fit/ggx_fresnel_albedo.npz, the albedo curves of GGX · Schlick behind the fit's energy bound.

    python benchmarks/make_albedo_table.py

For every masking of ``fitkit._lobes.ggx.GGX_MASKINGS``: a₁ (f0 = 1) and a₅ (f0 = 0) at the table's angles and
roughness values (``fitkit._fit._albedo_table``), by ``fitkit.albedo``'s dense quadrature, float64.
"""

import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

from fitkit._fit import _albedo_table as t  # noqa: E402
from fitkit._lobes.ggx import GGX_MASKINGS  # noqa: E402


def main():
    start = time.perf_counter()
    tables = {m: t.build(m) for m in GGX_MASKINGS}
    np.savez_compressed(t.PATH, **tables)
    print(f"wrote {t.PATH} ({t.PATH.stat().st_size} bytes) in {time.perf_counter() - start:.1f} s")


if __name__ == "__main__":
    main()
