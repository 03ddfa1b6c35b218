"""Readers and writers of measured BRDF data: CSV/TSV, Cornell spectral text, MERL binary;
readers of RGL (EPFL) ``.bsdf`` tensor files, ASTM E1392 text and ALTA text data; the manifest of a
spatially varying capture (``read_capture``: EXR images, one per light/view configuration).

``read(path)`` picks the reader by content and extension and returns
:class:`fitkit.Samples` with provenance (the file, channel names, notes with units,
scales and illuminant). Malformed files raise :class:`FormatError` (a ``ValueError``)
naming the file, the line/record/byte offset and what was expected; nothing is
half-loaded. Every writer is atomic. Formats are described in ``docs/formats.md``.
"""

from ._alta import ALTA_INPUTS as ALTA_INPUTS, ALTA_OUTPUTS as ALTA_OUTPUTS, read_alta as read_alta
from ._astm import read_astm as read_astm
from ._capture import Capture as Capture, CaptureImage as CaptureImage, read_capture as read_capture
from ._cornell import read_cornell as read_cornell, write_cornell as write_cornell
from ._csv import read_csv as read_csv, write_csv as write_csv
from ._detect import FORMATS as FORMATS, detect_format as detect_format, read as read, write as write
from ._errors import FormatError as FormatError
from ._merl import (
    MerlTable as MerlTable,
    merl_cell_directions as merl_cell_directions,
    merl_cell_index as merl_cell_index,
    read_merl as read_merl,
    read_merl_table as read_merl_table,
    write_merl as write_merl,
)
from ._rgl import read_rgl as read_rgl
from ._spectral import (
    channel_wavelength as channel_wavelength,
    spectral_to_rgb as spectral_to_rgb,
    spectral_to_rgb_matrix as spectral_to_rgb_matrix,
    wavelength_channel as wavelength_channel,
)
