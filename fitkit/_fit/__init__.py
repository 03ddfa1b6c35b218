"""The fitting engine: fit, fit_batch, result codes and containers."""

from ._batch import fit_batch as fit_batch
from ._fit import fit as fit
from ._options import FitOptions as FitOptions
from ._result import RESULTS as RESULTS, BatchFitResult as BatchFitResult, FitResult as FitResult
