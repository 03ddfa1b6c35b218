"""fitkit: fit normalized, energy-conserving polynomial reflectance lobes and export them.

The public surface is what this module re-exports; modules whose names start with an
underscore are private.
"""

from ._albedo import (
    MaxAlbedo as MaxAlbedo,
    albedo as albedo,
    max_albedo as max_albedo,
    normal_albedo as normal_albedo,
    normalized as normalized,
)
from ._approx import (
    Approximation as Approximation,
    Table as Table,
    approximate as approximate,
    approximation_table as approximation_table,
    chart_error_vs_exponent as chart_error_vs_exponent,
    chart_speed_accuracy as chart_speed_accuracy,
    read_approximation_table as read_approximation_table,
    write_approximation_tables as write_approximation_tables,
)
from ._checks import (
    CheckResult as CheckResult,
    check_nonnegative as check_nonnegative,
    check_reciprocity as check_reciprocity,
    white_furnace as white_furnace,
)
from ._lobes import (
    GGX as GGX,
    AbstractLobe as AbstractLobe,
    AbstractPolynomialLobe as AbstractPolynomialLobe,
    Beckmann as Beckmann,
    BlinnPhong as BlinnPhong,
    CosCubic as CosCubic,
    CosQuadratic as CosQuadratic,
    Lambert as Lambert,
    Lyon as Lyon,
    Phong as Phong,
    PolyLobe as PolyLobe,
    PolyNDF as PolyNDF,
    Scaled as Scaled,
    Schlick as Schlick,
    SchlickFresnel as SchlickFresnel,
)
from ._energy_report import albedo_report as albedo_report, load_brdf as load_brdf
from ._lobe_string import lobe_from_string as lobe_from_string
from ._model import Model as Model
from ._pipeline import fit_file as fit_file, read_samples as read_samples
from ._solver_chart import chart_solvers as chart_solvers, solver_timings as solver_timings
from ._fit import (
    RESULTS as RESULTS,
    BatchFitResult as BatchFitResult,
    enable_compilation_cache as enable_compilation_cache,
    FitOptions as FitOptions,
    FitResult as FitResult,
    fit as fit,
    fit_batch as fit_batch,
)
from ._model_file import (
    load_model as load_model,
    model_from_dict as model_from_dict,
    model_to_dict as model_to_dict,
    save_model as save_model,
)
from ._spec import LobeSpec as LobeSpec, ModelSpec as ModelSpec, parse_spec as parse_spec
from ._samples import Provenance as Provenance, Samples as Samples
from ._scene.scene import SCENES as SCENES, Scene as Scene, load_scene as load_scene
from ._scene.render import (
    ReferenceRender as ReferenceRender,
    render_sphere as render_sphere,
    render_sphere_from_samples as render_sphere_from_samples,
    sphere_alpha as sphere_alpha,
)
from ._scene.tabulate import (
    DEFAULT_TABULATION as DEFAULT_TABULATION,
    TABULATION_METHODS as TABULATION_METHODS,
    TabulatedBRDF as TabulatedBRDF,
    tabulate_samples as tabulate_samples,
)
from ._scene.imagemetrics import image_difference as image_difference
from ._scene.cost import spec_cost as spec_cost
from ._scene.reference import (
    DEFAULT_SELECT_LOSSES as DEFAULT_SELECT_LOSSES,
    DEFAULT_TREND as DEFAULT_TREND,
    reference_trend as reference_trend,
)
from ._scene.select import (
    DEFAULT_LADDER as DEFAULT_LADDER,
    DEFAULT_TOLERANCE as DEFAULT_TOLERANCE,
    Selection as Selection,
    select_model as select_model,
)
from ._scene.report import write_report as write_report
from ._version import __version__ as __version__
