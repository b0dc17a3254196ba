"""Tensor decompositions (know nothing of BTFs): tensor train and Tucker."""

from .base import Decomposition
from .tt import TensorTrain, tt_svd

__all__ = ["Decomposition", "TensorTrain", "tt_svd"]
