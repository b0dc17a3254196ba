"""Tensor decompositions (know nothing of BTFs): tensor train and Tucker."""

from .base import Decomposition
from .tt import TensorTrain, tt_svd
from .tucker import Tucker, tucker

__all__ = ["Decomposition", "TensorTrain", "Tucker", "tt_svd", "tucker"]
