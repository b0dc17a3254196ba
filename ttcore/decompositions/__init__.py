"""Tensor decompositions (know nothing of BTFs): tensor train and Tucker."""

from .base import Decomposition
from .tucker import Tucker, tucker

__all__ = ["Decomposition", "Tucker", "tucker"]
