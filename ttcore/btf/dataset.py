"""The BTF data model: a 5-D array with named axes and its direction tables."""

from __future__ import annotations

import abc
import math
from dataclasses import dataclass, field, replace
from typing import Any, Literal

import numpy as np
from numpy.typing import NDArray

from .directions import Directions

__all__ = ["AXES", "BTF", "Encoding", "LazyArray", "peak_kind"]

#: Canonical axis order of every BTF array.
AXES: tuple[str, ...] = ("x", "y", "c", "v", "l")

Encoding = Literal["srgb8", "linear"]
"""``"srgb8"``: 8-bit gamma-encoded values in 0..255 (UBO2003 JPEGs);
``"linear"``: linear float radiance (HDR image stacks)."""

_Index = slice | NDArray[np.integer] | list[int] | None


class LazyArray(abc.ABC):
    """BTF data decoded on demand (e.g. :class:`ttcore.btf.factored.FactoredBTF`).

    Besides ``shape``, ``ndim`` and ``dtype``: ``a[...]`` with an integer on some axis
    decodes (a numpy array), with slices and index arrays only it returns a lazy view;
    ``numpy.asarray(a)`` decodes everything (memory permitting); :attr:`peak` is the
    data maximum and :meth:`display_peak` a cheap display scale.
    """

    @property
    @abc.abstractmethod
    def shape(self) -> tuple[int, ...]: ...

    @property
    def ndim(self) -> int:
        return len(self.shape)

    @property
    def size(self) -> int:
        """Number of values (as ``numpy.ndarray.size``)."""
        return math.prod(self.shape)

    @property
    def itemsize(self) -> int:
        """Bytes of one decoded value."""
        return self.dtype.itemsize

    @property
    @abc.abstractmethod
    def dtype(self) -> np.dtype: ...

    @abc.abstractmethod
    def __getitem__(self, key: Any) -> Any: ...

    @abc.abstractmethod
    def __array__(self, dtype: Any = None, copy: bool | None = None) -> np.ndarray: ...

    @property
    @abc.abstractmethod
    def peak(self) -> float: ...

    @abc.abstractmethod
    def display_peak(self) -> float: ...


@dataclass(eq=False)
class BTF:
    """A bidirectional texture function.

    Attributes
    ----------
    data
        Array of shape ``(X, Y, C, V, L)``, uint8 (``"srgb8"``) or float32
        (``"linear"`` or srgb8 values as floats), or a :class:`LazyArray` of that
        shape decoded on demand. ``x`` runs left to right (image columns), ``y`` top
        to bottom (image rows).
    views, lights
        Direction tables with ``V`` and ``L`` entries.
    encoding
        How values are encoded (see :data:`Encoding`).
    name
        Short human-readable name.
    provenance
        Where the data came from (source path, generator and parameters, crops).
    """

    data: np.ndarray | LazyArray
    views: Directions
    lights: Directions
    encoding: Encoding = "srgb8"
    name: str = "btf"
    provenance: dict[str, Any] = field(default_factory=dict)

    def __post_init__(self) -> None:
        a = self.data
        if not isinstance(a, (np.ndarray, LazyArray)):
            raise TypeError(f"BTF data must be a numpy array, got {type(a).__name__}")
        if a.ndim != 5:
            raise ValueError(f"BTF data must have 5 axes {AXES}, got shape {a.shape}")
        if a.dtype not in (np.uint8, np.float16, np.float32):
            raise ValueError(f"BTF data must be uint8, float16 or float32, got {a.dtype}")
        if 0 in a.shape:
            raise ValueError(f"BTF data is empty: shape {a.shape}")
        if a.shape[3] != len(self.views) or a.shape[4] != len(self.lights):
            raise ValueError(
                f"data has {a.shape[3]} views and {a.shape[4]} lights but the direction tables "
                f"have {len(self.views)} and {len(self.lights)}"
            )
        if self.encoding not in ("srgb8", "linear"):
            raise ValueError(f"encoding must be 'srgb8' or 'linear', got {self.encoding!r}")

    @property
    def shape(self) -> tuple[int, int, int, int, int]:
        """``(X, Y, C, V, L)``."""
        return tuple(int(s) for s in self.data.shape)  # type: ignore[return-value]

    @property
    def lazy(self) -> bool:
        """Whether the data is decoded on demand (a :class:`LazyArray`)."""
        return isinstance(self.data, LazyArray)

    @property
    def peak(self) -> float:
        """Peak value for PSNR: 255 for 8-bit data, else the maximum of the data.

        For lazy data the maximum costs one decoding pass the first time.
        """
        if self.encoding == "srgb8":
            return 255.0
        if isinstance(self.data, LazyArray):
            return float(self.data.peak)
        return float(np.max(self.data))

    @property
    def peak_kind(self) -> str:
        """What :attr:`peak` is, for labels: ``"8-bit (255)"`` or ``"data maximum"``."""
        return peak_kind(self.encoding)

    @property
    def display_peak(self) -> float:
        """A scale for showing linear data: :attr:`peak`, or a cheap estimate for lazy data."""
        if self.encoding != "srgb8" and isinstance(self.data, LazyArray):
            return float(self.data.display_peak())
        return self.peak

    def image(self, v: int, l: int) -> np.ndarray:  # noqa: E741
        """The RGB image at view ``v`` and light ``l`` as ``(Y, X, C)`` rows x columns (a view)."""
        return self.data[:, :, :, v, l].transpose(1, 0, 2)

    def crop(self, x: _Index = None, y: _Index = None, views: _Index = None,
             lights: _Index = None, step: int | tuple[int, int] = 1) -> BTF:
        """A sub-BTF, copying no more than the result.

        Parameters
        ----------
        x, y
            Slices (or index arrays) of the texel axes.
        views, lights
            Index arrays or slices selecting directions (the direction tables follow).
        step
            Spatial down-sampling stride, one int or ``(sx, sy)``.

        Returns
        -------
        BTF
            Slices give views of this BTF's array (no copy); index arrays copy the result only.
        """
        sx, sy = (step, step) if isinstance(step, int) else step
        if sx < 1 or sy < 1:
            raise ValueError(f"step must be >= 1, got {step}")
        xs = x if x is not None else slice(None)
        ys = y if y is not None else slice(None)
        if isinstance(xs, slice):
            xs = slice(xs.start, xs.stop, (xs.step or 1) * sx)
        else:
            xs = np.asarray(xs)[::sx]
        if isinstance(ys, slice):
            ys = slice(ys.start, ys.stop, (ys.step or 1) * sy)
        else:
            ys = np.asarray(ys)[::sy]
        vs = views if views is not None else slice(None)
        ls = lights if lights is not None else slice(None)
        data = self.data
        # index one axis at a time so basic slices stay views
        for axis, sel in ((0, xs), (1, ys), (3, vs), (4, ls)):
            key: list[Any] = [slice(None)] * 5
            key[axis] = sel
            data = data[tuple(key)]
        if 0 in data.shape:
            raise ValueError(f"crop selects nothing: resulting shape {data.shape}")
        vidx = np.arange(len(self.views))[vs]
        lidx = np.arange(len(self.lights))[ls]
        prov = dict(self.provenance)
        prov.setdefault("crops", [])
        prov["crops"] = [*prov["crops"], {"x": _describe(xs), "y": _describe(ys),
                                          "views": _describe(vs), "lights": _describe(ls)}]
        return replace(self, data=data, views=self.views.subset(vidx),
                       lights=self.lights.subset(lidx), provenance=prov)

    def metadata(self) -> dict[str, Any]:
        """JSON-able description (everything but the array)."""
        return {"name": self.name, "shape": list(self.shape), "axes": list(AXES),
                "dtype": str(self.data.dtype), "encoding": self.encoding,
                "views": self.views.to_dict(), "lights": self.lights.to_dict(),
                "provenance": self.provenance}


def peak_kind(encoding: str) -> str:
    """What the PSNR peak of data with ``encoding`` is, for labels: ``"8-bit (255)"`` for
    ``"srgb8"``, else (HDR, linear) ``"data maximum"``."""
    return "8-bit (255)" if encoding == "srgb8" else "data maximum"


def _describe(sel: Any) -> Any:
    if isinstance(sel, slice):
        return [sel.start, sel.stop, sel.step]
    return [int(i) for i in np.asarray(sel).reshape(-1)]
