"""Polynomial approximations of cosⁿ lobes, coefficient tables, cost and accuracy charts (issue 4).

``approximate`` fits an energy-exact minimax :class:`fitkit.PolyLobe` (or a seed
full-hemisphere form) to a target lobe; ``approximation_table`` collects fits over
exponents into a :class:`Table` written as JSON / C / GLSL / HLSL / EXR;
``chart_speed_accuracy`` and ``chart_error_vs_exponent`` plot cost against error.
See docs/approximation.md.
"""

from ._charts import chart_error_vs_exponent as chart_error_vs_exponent, chart_speed_accuracy as chart_speed_accuracy
from ._metrics import Metrics as Metrics, lobe_metrics as lobe_metrics
from ._minimax import Approximation as Approximation, approximate as approximate
from ._table_files import Table as Table, read_approximation_table as read_approximation_table
from ._tables import (
    approximation_table as approximation_table,
    write_approximation_tables as write_approximation_tables,
)
from ._targets import Target as Target, as_target as as_target
