"""Spatially varying captures fitted texel by texel: the images staged once on disk (``stage``) and the tiled,
warm-started, resumable fit that writes EXR parameter maps (``fit``). The capture format and its reader are
``fitkit.io`` (``read_capture``)."""
