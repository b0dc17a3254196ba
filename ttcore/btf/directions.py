"""Direction sets on the upper hemisphere (view and light sampling of a BTF)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import ArrayLike, NDArray

__all__ = ["Directions", "bonn81"]

# (theta in degrees, number of azimuth samples) per ring of the Bonn sampling (UBO2003, ATRIUM)
BONN_RINGS: tuple[tuple[float, int], ...] = ((0, 1), (15, 6), (30, 12), (45, 18), (60, 20),
                                              (75, 24))


@dataclass(frozen=True, eq=False)
class Directions:
    """An ordered set of directions given by polar angles in degrees.

    ``theta`` is measured from the surface normal (z), ``phi`` counter-clockwise
    from x in [0, 360). The unit vector of a direction is
    ``(sin t cos p, sin t sin p, cos t)``.

    Parameters
    ----------
    theta, phi
        Equal-length 1-D sequences of angles in degrees; ``theta`` in [0, 90].
    """

    theta: NDArray[np.float64]
    phi: NDArray[np.float64]
    vectors: NDArray[np.float64] = field(init=False, repr=False)

    def __init__(self, theta: ArrayLike, phi: ArrayLike) -> None:
        t = np.array(theta, dtype=np.float64).reshape(-1)
        p = np.array(phi, dtype=np.float64).reshape(-1)
        if t.shape != p.shape:
            raise ValueError(f"theta and phi differ in length: {t.size} and {p.size}")
        if t.size == 0:
            raise ValueError("a direction set needs at least one direction")
        if not (np.isfinite(t).all() and np.isfinite(p).all()):
            raise ValueError("direction angles must be finite numbers")
        if t.min() < 0 or t.max() > 90:
            raise ValueError(
                f"theta must lie in [0, 90] degrees (upper hemisphere), got {t.min()}..{t.max()}"
            )
        p = np.mod(p, 360.0)
        tr, pr = np.radians(t), np.radians(p)
        vec = np.stack([np.sin(tr) * np.cos(pr), np.sin(tr) * np.sin(pr), np.cos(tr)], axis=1)
        for arr in (t, p, vec):
            arr.setflags(write=False)
        object.__setattr__(self, "theta", t)
        object.__setattr__(self, "phi", p)
        object.__setattr__(self, "vectors", vec)

    def __len__(self) -> int:
        return int(self.theta.size)

    def __eq__(self, other: object) -> bool:
        if not isinstance(other, Directions):
            return NotImplemented
        return len(self) == len(other) and bool(np.allclose(self.vectors, other.vectors,
                                                            atol=1e-9))

    def __hash__(self) -> int:
        return hash((len(self), tuple(np.round(self.theta, 6)), tuple(np.round(self.phi, 6))))

    @classmethod
    def from_vectors(cls, vectors: ArrayLike) -> Directions:
        """Build from ``(K, 3)`` vectors (normalised here; z must be >= 0)."""
        v = np.asarray(vectors, dtype=np.float64).reshape(-1, 3)
        n = np.linalg.norm(v, axis=1)
        if (n == 0).any():
            raise ValueError("zero-length direction vector")
        v = v / n[:, None]
        theta = np.degrees(np.arccos(np.clip(v[:, 2], -1, 1)))
        phi = np.degrees(np.arctan2(v[:, 1], v[:, 0]))
        return cls(np.round(theta, 9), np.round(np.mod(phi, 360.0), 9))

    def subset(self, indices: Sequence[int] | NDArray[np.integer]) -> Directions:
        """The directions at ``indices``, in that order."""
        idx = np.asarray(indices, dtype=np.intp).reshape(-1)
        return Directions(self.theta[idx], self.phi[idx])

    def nearest(self, vectors: ArrayLike) -> NDArray[np.intp]:
        """Index of the nearest sampled direction (largest cosine) for each query vector.

        Parameters
        ----------
        vectors
            ``(M, 3)`` or ``(3,)`` query directions (need not be normalised).

        Returns
        -------
        numpy.ndarray
            ``(M,)`` indices (a 0-d array for a single ``(3,)`` query).
        """
        q = np.asarray(vectors, dtype=np.float64)
        single = q.ndim == 1
        q = q.reshape(-1, 3)
        idx = np.argmax(q @ self.vectors.T, axis=1)
        return idx[0] if single else idx

    def nearest_k(self, vectors: ArrayLike, k: int = 3,
                  sharpness: float = 40.0) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
        """The ``k`` nearest sampled directions and blending weights summing to one.

        Weights fall off with angular distance as ``exp(sharpness * (cos - 1))``,
        so a query on a sample gets (almost) all the weight of that sample.

        Returns
        -------
        (indices, weights)
            Both ``(M, k)``.
        """
        q = np.asarray(vectors, dtype=np.float64).reshape(-1, 3)
        q = q / np.maximum(np.linalg.norm(q, axis=1, keepdims=True), 1e-300)
        k = max(1, min(int(k), len(self)))
        cos = q @ self.vectors.T
        idx = np.argpartition(-cos, k - 1, axis=1)[:, :k]
        c = np.take_along_axis(cos, idx, axis=1)
        order = np.argsort(-c, axis=1)
        idx, c = np.take_along_axis(idx, order, 1), np.take_along_axis(c, order, 1)
        w = np.exp(sharpness * (c - 1.0))
        w /= w.sum(axis=1, keepdims=True)
        return idx, w

    def mirror(self, index: int | NDArray[np.integer]) -> NDArray[np.intp] | int:
        """Index of the direction mirrored about the normal (theta, phi + 180 degrees)."""
        i = np.asarray(index, dtype=np.intp)
        m = self.vectors[i] * np.array([-1.0, -1.0, 1.0])
        out = self.nearest(m.reshape(-1, 3)).reshape(i.shape)
        return int(out) if out.ndim == 0 else out

    def to_dict(self) -> dict[str, list[float]]:
        """JSON-able form: ``{"theta": [...], "phi": [...]}`` in degrees."""
        return {"theta": [float(t) for t in self.theta], "phi": [float(p) for p in self.phi]}

    @classmethod
    def from_dict(cls, d: dict[str, Sequence[float]]) -> Directions:
        """Inverse of :meth:`to_dict`."""
        try:
            return cls(d["theta"], d["phi"])
        except (KeyError, TypeError) as exc:
            raise ValueError(f"a direction set needs 'theta' and 'phi' lists: {exc}") from None


def bonn81() -> Directions:
    """The 81-direction sampling of UBO2003 and ATRIUM (views and lights alike).

    Rings of theta = 0, 15, 30, 45, 60, 75 degrees with 1, 6, 12, 18, 20, 24
    samples, phi ascending from 0 in equal steps; index 0 is the normal.
    """
    theta, phi = [], []
    for t, n in BONN_RINGS:
        for k in range(n):
            theta.append(t)
            phi.append(360.0 * k / n)
    return Directions(theta, phi)
