"""BTF datasets: the data model, direction tables, readers, writers and synthetic materials."""

from .dataset import AXES, BTF, Encoding
from .directions import Directions, bonn81
from .synthetic import default, materials, synthetic

__all__ = ["AXES", "BTF", "Directions", "Encoding", "bonn81", "default", "materials", "synthetic"]
