"""Beyond memory and beyond one machine: streamed decompositions of chunked BTF stores.

- :func:`tt_svd_store`, :func:`tucker_store`: TT-SVD and Tucker of a
  :class:`~ttcore.btf.zarrstore.BTFStore` read chunk by chunk within a memory
  budget, the plan (:class:`Plan`) stated and checked before any work;
- the passes run in this process or as dask.distributed tasks (``client=``);
- :mod:`ttcore.scale.batch`: many materials or settings as independent tasks.

Needs the ``scale`` extra (zarr, dask.distributed) only for the features that use it.
"""

from .._extras import MissingExtraError, available
from .budget import BudgetError, Plan, default_budget, parse_size
from .engine import DaskEngine, Engine, LocalEngine, make_engine, one_blas_thread
from .tt import plan_tt, tt_svd_store
from .tucker import plan_tucker, tucker_store

__all__ = ["BudgetError", "DaskEngine", "Engine", "LocalEngine", "MissingExtraError", "Plan",
           "available", "default_budget",
           "make_engine", "one_blas_thread", "parse_size", "plan_tt", "plan_tucker", "tt_svd_store",
           "tucker_store"]
