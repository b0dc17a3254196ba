"""The linear-algebra layer under the decompositions (numpy/scipy only, knows no tensors' meaning).

- :mod:`~ttcore.linalg.norms`: squared norms and differences accumulated in float64,
  block by block; the relative difference of two tensors from inner products.
- :mod:`~ttcore.linalg.operands`: matrices read in blocks converted on the fly (an
  unfolding of a strided, any-dtype tensor), BLAS ``syrk`` accumulation.
- :mod:`~ttcore.linalg.unfoldings`: mode-``n`` Gram matrices and projections of a tensor, streamed.
- :mod:`~ttcore.linalg.eig`: eigenpairs of Gram matrices (full or partial; a dominant
  eigenvalue deflated, refined in float64) and rank selection from a tail budget.
- :mod:`~ttcore.linalg.truncation`: the one truncation ladder - the smallest rank whose
  *measured* discarded energy fits a budget - for either side of a matrix (``M ~ U C`` or
  ``M ~ C V^T``), by Gram + eigh, a randomized range finder or an exact SVD; its value type
  is :class:`~ttcore.linalg.truncated.Truncation`.
- :mod:`~ttcore.linalg.randomized`: the adaptive randomized range finder for a short side
  too large for a Gram, which gives way to the Gram when the rank turns out near full.
"""

from .norms import relative_difference, sq_diff, sq_norm
from .truncation import Truncation, truncate

__all__ = ["Truncation", "relative_difference", "sq_diff", "sq_norm", "truncate"]
