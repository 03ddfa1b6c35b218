"""data_synth: synthetic gonioreflectometer campaigns with known truth.

Imports fitkit, never the other way round. Public surface:

* geometries: :func:`geometry` (dispatcher over :data:`GEOMETRIES`, string form
  ``"name:key=val,..."``), :func:`parse_geometry`, :func:`apply_limits`;
* ground truth: :func:`preset`, :func:`spectral_preset` (:data:`PRESETS`, :data:`WAVELENGTHS`);
* noise: :func:`parse_noise`, :func:`apply_noise` (:data:`NOISES`);
* campaigns: :func:`synthesize`, :func:`to_rgb`, :func:`write_campaign`;
* spatially varying captures: :func:`synthesize_capture` (a folder of EXR images and its manifest),
  :func:`capture_rig` (dispatcher over :data:`RIGS`);
* the demo: :func:`run_demo`, and :func:`compare_to_truth` (a known truth beside a fit).

See docs/synth.md.
"""

from ._campaign import resolve_material as resolve_material, synthesize as synthesize, write_campaign as write_campaign
from ._capture import RIGS as RIGS, capture_rig as capture_rig, synthesize_capture as synthesize_capture
from ._demo import DEMO as DEMO, compare_to_truth as compare_to_truth, run_demo as run_demo
from ._geometry import (
    GEOMETRIES as GEOMETRIES,
    apply_limits as apply_limits,
    geometry as geometry,
    half_diff_to_dirs as half_diff_to_dirs,
    merl_bin_centres as merl_bin_centres,
    parse_geometry as parse_geometry,
)
from ._noise import (
    NOISES as NOISES,
    Campaign as Campaign,
    NoiseTerm as NoiseTerm,
    apply_noise as apply_noise,
    format_noise as format_noise,
    parse_noise as parse_noise,
)
from ._presets import (
    PRESETS as PRESETS,
    SPECTRA as SPECTRA,
    WAVELENGTHS as WAVELENGTHS,
    preset as preset,
    spectral_preset as spectral_preset,
)
from ._spectral import ILLUMINANT as ILLUMINANT, OBSERVER as OBSERVER, rgb_matrix as rgb_matrix, to_rgb as to_rgb
