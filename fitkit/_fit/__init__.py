"""The fitting engine: fit, fit_batch, result codes and containers."""

from ._batch import fit_batch as fit_batch
from ._fit import FitOptions as FitOptions, fit as fit
from ._result import BatchFitResult as BatchFitResult, FitResult as FitResult, RESULTS as RESULTS
from ._cache import enable_compilation_cache as enable_compilation_cache
