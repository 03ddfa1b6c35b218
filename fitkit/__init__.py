"""fitkit: fit normalized, energy-conserving polynomial reflectance lobes and export them.

The public surface is what this module re-exports; modules whose names start with an
underscore are private.

The names are loaded on first use (PEP 562 ``__getattr__``): ``import fitkit`` imports neither JAX nor
any submodule, so a command that refuses a bad file or option answers before JAX is loaded (about 1.5 s
on a 2-core machine), and ``fitkit.io`` or ``fitkit.export`` alone load only what they use.
"""

import importlib

from ._version import __version__ as __version__

#: submodule → the public names it defines (``fitkit.X`` imports the submodule of ``X`` on first use)
_PUBLIC = {
    '._albedo': ('MaxAlbedo', 'albedo', 'max_albedo', 'normal_albedo', 'normalized'),
    '._approx': (
        'Approximation', 'Table', 'approximate', 'approximation_table', 'chart_error_vs_exponent',
        'chart_speed_accuracy', 'read_approximation_table', 'write_approximation_tables',
    ),
    '._checks': ('CheckResult', 'check_nonnegative', 'check_reciprocity', 'white_furnace'),
    '._lobes': (
        'GGX', 'AbstractLobe', 'AbstractPolynomialLobe', 'Beckmann', 'BlinnPhong', 'CosCubic', 'CosQuadratic',
        'Lambert', 'Lyon', 'Phong', 'PolyLobe', 'PolyNDF', 'Scaled', 'Schlick', 'SchlickFresnel',
    ),
    '._energy_report': ('albedo_report', 'load_brdf'),
    '._lobe_string': ('lobe_from_string',),
    '._model': ('Model',),
    '._pipeline': ('fit_file',),
    '._many': ('fit_many', 'read_results'),
    '._capture.fit': ('CaptureFit', 'fit_capture'),
    '.io._detect': ('read_samples',),
    '._solver_chart': ('chart_solvers', 'solver_timings'),
    '._fit': ('RESULTS', 'BatchFitResult', 'FitOptions', 'FitResult', 'fit', 'fit_batch'),
    '._cachedir': ('enable_compilation_cache',),
    '._model_file': ('load_model', 'model_from_dict', 'model_to_dict', 'save_model'),
    '._spec': ('LobeSpec', 'ModelSpec', 'parse_spec'),
    '._samples': ('Provenance', 'Samples'),
    '._scene.scene': ('SCENES', 'Scene', 'load_scene'),
    '._scene.mitsuba_render': ('render_mitsuba', 'write_render'),
    '._scene.render': ('ReferenceRender', 'render_sphere', 'render_sphere_from_samples', 'sphere_alpha'),
    '._scene.tabulate': ('DEFAULT_TABULATION', 'TABULATION_METHODS', 'TabulatedBRDF', 'tabulate_samples'),
    '._scene.imagemetrics': ('image_difference',),
    '._scene.cost': ('spec_cost',),
    '._scene.reference': ('DEFAULT_SELECT_LOSSES', 'DEFAULT_TREND', 'reference_trend'),
    '._scene.select': ('DEFAULT_LADDER', 'DEFAULT_TOLERANCE', 'Selection', 'select_model'),
    '._scene.report': ('write_report',),
}
#: public name → its submodule
_WHERE = {name: module for module, names in _PUBLIC.items() for name in names}
#: the public subpackages, loaded as attributes on first use like the names
_SUBPACKAGES = ("io", "export")

__all__ = [*_WHERE, "__version__"]


def __getattr__(name):
    if name in _WHERE:
        value = getattr(importlib.import_module(_WHERE[name], __name__), name)
        globals()[name] = value  # later lookups are plain attribute reads
        return value
    if name in _SUBPACKAGES:
        return importlib.import_module(f".{name}", __name__)
    raise AttributeError(f"module 'fitkit' has no attribute {name!r}")


def __dir__():
    return sorted({*globals(), *_WHERE, *_SUBPACKAGES})
