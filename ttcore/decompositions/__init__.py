"""Tensor decompositions (know nothing of BTFs): tensor train and Tucker."""

from .base import Decomposition

__all__ = ["Decomposition"]
