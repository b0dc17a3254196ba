"""Render a BTF on a mesh by decoding only the (texel, view, light) triples a frame shows.

numpy only (no GUI, VTK or plotting imports), so the application, benchmarks and
tests share it. A frame is computed in texture space, in three steps:

1. :func:`bake` (once per mesh and texture size) rasterises the mesh's triangles
   into a texture *atlas*: every atlas texel whose centre a triangle covers gets
   its surface point, normal and tangent frame and the BTF texel ``(x, y)`` it
   shows. The atlas is the mesh's own texture (coordinates in ``[0, 1]``, no
   overlaps); the material may tile ``repeat`` times across it.
2. :func:`plan` (per camera and light) keeps the texels that are *visible* -
   facing the camera and inside the view frustum - computes the view and light
   directions in each texel's tangent frame, maps them to the sampled directions
   (``"nearest"``, or ``"interpolated"``: the ``k`` nearest views times the ``k``
   nearest lights with product weights) and collects the distinct
   ``(x, y, v, l)`` queries, sorted so queries sharing a ``(v, l)`` pair are
   adjacent.
3. :func:`decode` asks a decoder for exactly those queries, through
   :meth:`ttcore.Decomposition.grouped_fibers` (grouped by the shared view and
   light indices), and :func:`compose` blends the answers into the atlas image.

:func:`render` does 2 and 3 for one decoder and reports counts and timings.

Conventions
-----------
* The tangent frame of a texel is ``t = dP/du``, ``b = n x t``, ``n`` the outward
  normal; BTF directions ``(sin th cos ph, sin th sin ph, cos th)`` live in
  ``(t, b, n)``. BTF texel ``x`` grows along ``u`` and ``y`` along ``v`` (the
  frame in which :mod:`ttcore.btf.synthetic` renders its materials: x, y and
  the normal right-handed), so a material is never mirrored on the surface.
* Atlas images are returned as ``(H, W, C)`` rows top to bottom, the way images
  are uploaded as textures: atlas row ``r`` has texture coordinate
  ``v = 1 - (r + 0.5) / H`` and column ``c`` has ``u = (c + 0.5) / W``. On a
  unit plane with one tile and an atlas of the material's size, atlas texel
  ``(r, c)`` shows BTF texel ``(x, y) = (c, H - 1 - r)``.
* Directions beyond the sampled 75 degrees (nothing is measured there):
  a **view** beyond 75 degrees is *clamped* - it uses the nearest sampled
  directions, which lie on the 75-degree ring (texels facing away from the
  camera are not visible and not decoded). A **light** beyond 75 degrees
  *fades* by default: the decoded value is scaled by ``cos(th_l) / cos(75)``
  (1 at 75 degrees, 0 at the horizon, the fall of the irradiance the 75-degree
  samples were measured with), applied to linear radiance (for ``"srgb8"`` data
  the encoded value is scaled by that factor to the power 1/2.2).
  ``beyond="clamp"`` uses the 75-degree samples unscaled instead. A light below
  the horizon leaves the texel black (0) and is not decoded.
* Visibility is conservative: a texel is decoded when it faces the camera
  (``n . w_v > -horizon``), lies inside the frustum and is not clearly behind
  another part of the mesh. The depth test (:func:`depth_buffer`, ``depth=`` rows)
  hides a texel only when it lies behind the nearest surface at every pixel within
  one of its own, so a frame never lacks a texel it shows; it may decode a few
  hidden ones next to an occluder's silhouette.
"""

from __future__ import annotations

import logging
import math
import time
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np
from numpy.typing import ArrayLike, NDArray

from .btf.directions import Directions
from .decompositions.base import Decomposition

__all__ = ["MESHES", "Camera", "Frame", "Light", "Mesh", "Plan", "Surface", "bake", "bake_mesh",
           "builtin_mesh", "compose", "decode", "depth_buffer", "plan", "prepare", "render"]

log = logging.getLogger(__name__)

Mode = Literal["nearest", "interpolated"]
Beyond = Literal["fade", "clamp"]

#: Largest sampled polar angle of the Bonn sampling (degrees); see the module notes.
MAX_THETA = 75.0
_F = np.float64


def _unit(a: ArrayLike, what: str) -> NDArray[np.float64]:
    v = np.asarray(a, dtype=_F).reshape(3)
    n = float(np.linalg.norm(v))
    if not np.isfinite(v).all() or n == 0:
        raise ValueError(f"{what} must be a finite non-zero 3-vector, got {v.tolist()}")
    return v / n


def _normalize_rows(a: NDArray[np.float64]) -> NDArray[np.float64]:
    n = np.linalg.norm(a, axis=1, keepdims=True)
    return a / np.maximum(n, 1e-300)


@dataclass(frozen=True)
class Camera:
    """A pinhole (or parallel-projection) camera, with VTK's parameters.

    Parameters
    ----------
    position, focal_point, up
        World coordinates; ``up`` need not be orthogonal to the view direction.
    view_angle
        Vertical field of view in degrees (perspective).
    aspect
        Viewport width over height.
    parallel
        Orthographic projection: every view ray is parallel to the view direction.
    parallel_scale
        Half the viewport height in world units (orthographic).
    clipping
        ``(near, far)`` distances along the view direction; ``None``: no depth limit
        (only points in front of a perspective camera count).
    """

    position: tuple[float, float, float]
    focal_point: tuple[float, float, float] = (0.0, 0.0, 0.0)
    up: tuple[float, float, float] = (0.0, 0.0, 1.0)
    view_angle: float = 30.0
    aspect: float = 1.0
    parallel: bool = False
    parallel_scale: float = 1.0
    clipping: tuple[float, float] | None = None

    def basis(self) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
        """Unit ``(forward, right, up)`` vectors of the camera."""
        f = _unit(np.subtract(self.focal_point, self.position), "the view direction")
        r = np.cross(f, _unit(self.up, "the camera's up vector"))
        if np.linalg.norm(r) < 1e-9:
            raise ValueError("the camera's up vector is parallel to its view direction")
        r /= np.linalg.norm(r)
        return f, r, np.cross(r, f)

    def to_surface(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unit vectors from ``points`` (M, 3) towards the camera (the view directions)."""
        if self.parallel:
            f = self.basis()[0].astype(points.dtype)
            return np.broadcast_to(-f, points.shape).copy()
        return _normalize_rows(np.asarray(self.position, points.dtype) - points)

    def project(self, points: NDArray[np.floating]
                ) -> tuple[NDArray[np.floating], NDArray[np.floating], NDArray[np.floating]]:
        """Screen coordinates of ``points`` (M, 3): ``(sx, sy, depth)``.

        ``sx`` and ``sy`` run from -1 to 1 across the viewport (``sy`` upwards);
        ``depth`` is the distance along the view direction (for a perspective camera
        only points with ``depth > 0`` have meaningful ``sx, sy``).
        """
        f, r, u = (e.astype(points.dtype) for e in self.basis())
        d = points - np.asarray(self.position, points.dtype)
        z, x, y = d @ f, d @ r, d @ u
        if self.parallel:
            half_h = np.asarray(self.parallel_scale, points.dtype)
        else:
            half_h = np.where(z > 0, z, 1.0) * math.tan(math.radians(self.view_angle) / 2)
        return x / (half_h * self.aspect), y / half_h, z

    def in_view(self, points: NDArray[np.float64], margin: float = 0.02) -> NDArray[np.bool_]:
        """Whether ``points`` (M, 3) lie inside the view frustum (enlarged by ``margin``)."""
        sx, sy, z = self.project(points)
        ok = (np.abs(sx) <= 1 + margin) & (np.abs(sy) <= 1 + margin)
        if not self.parallel:
            ok &= z > 0
        if self.clipping is not None:
            near, far = self.clipping
            ok &= (z >= near) & (z <= far)
        return ok


@dataclass(frozen=True)
class Light:
    """A distant light (``direction`` towards it) or a point light at ``position``."""

    direction: tuple[float, float, float] = (0.0, 0.0, 1.0)
    position: tuple[float, float, float] | None = None

    @classmethod
    def from_angles(cls, azimuth: float, elevation: float) -> Light:
        """A distant light from azimuth and elevation in world coordinates.

        Parameters
        ----------
        azimuth
            Degrees from +x towards +y.
        elevation
            Degrees above the xy plane (negative: below it).
        """
        a, e = math.radians(azimuth), math.radians(elevation)
        return cls(direction=(math.cos(e) * math.cos(a), math.cos(e) * math.sin(a),
                              math.sin(e)))

    def to_light(self, points: NDArray[np.float64]) -> NDArray[np.float64]:
        """Unit vectors from ``points`` (M, 3) towards the light."""
        if self.position is None:
            d = _unit(self.direction, "the light direction").astype(points.dtype)
            return np.broadcast_to(d, points.shape).copy()
        return _normalize_rows(np.asarray(self.position, points.dtype) - points)


@dataclass(frozen=True, eq=False)
class Surface:
    """Surface points behind the covered texels of a texture atlas (see :func:`bake`).

    Attributes
    ----------
    shape
        Atlas ``(H, W)`` in texels (rows, columns).
    material
        ``(X, Y)`` texels of the BTF the atlas shows.
    atlas
        ``(K,)`` flat atlas index ``row * W + column`` of each sample.
    texel
        ``(K, 2)`` BTF texel ``(x, y)`` each sample shows.
    position, normal, tangent, bitangent
        ``(K, 3)`` float32 world position and orthonormal frame ``(t, b, n)`` per sample.
    occluders
        The mesh's ``(P, 3)`` float32 vertices and ``(T, 3)`` triangles, for the depth
        test of :func:`plan` (``None``: no depth test).
    """

    shape: tuple[int, int]
    material: tuple[int, int]
    atlas: NDArray[np.intp]
    texel: NDArray[np.intp]
    position: NDArray[np.float32]
    normal: NDArray[np.float32]
    tangent: NDArray[np.float32]
    bitangent: NDArray[np.float32]
    occluders: tuple[NDArray[np.float32], NDArray[np.intp]] | None = None

    def __len__(self) -> int:
        return int(self.atlas.size)


@dataclass(frozen=True, eq=False)
class Mesh:
    """A triangle mesh with texture coordinates in ``[0, 1]`` (a non-overlapping atlas).

    Attributes
    ----------
    points
        ``(P, 3)`` vertex positions.
    uv
        ``(P, 2)`` texture coordinates in ``[0, 1]``.
    triangles
        ``(T, 3)`` vertex indices, counter-clockwise in ``uv`` seen from outside.
    quads
        ``(Q, 4)`` the same surface as quads for grid meshes (``None`` otherwise).
    repeat
        How many times a material tiles across the atlas along ``u`` and ``v``
        (the default look of this mesh).
    """

    points: NDArray[np.float64]
    uv: NDArray[np.float64]
    triangles: NDArray[np.intp]
    quads: NDArray[np.intp] | None = None
    repeat: tuple[float, float] = (1.0, 1.0)


#: The built-in meshes of :func:`builtin_mesh`.
MESHES: tuple[str, ...] = ("plane", "sphere", "cylinder", "cloth")


def _grid(points: NDArray[np.float64], u: NDArray[np.float64], v: NDArray[np.float64],
          nu: int, nv: int, repeat: tuple[float, float]) -> Mesh:
    i, j = np.meshgrid(np.arange(nu - 1), np.arange(nv - 1), indexing="xy")
    a = (j * nu + i).ravel()
    quads = np.column_stack([a, a + 1, a + 1 + nu, a + nu]).astype(np.intp)
    tris = np.concatenate([quads[:, [0, 1, 2]], quads[:, [0, 2, 3]]])
    return Mesh(points, np.column_stack([u.ravel(), v.ravel()]), tris, quads, repeat)


def builtin_mesh(name: str) -> Mesh:
    """A built-in grid mesh with atlas texture coordinates and its default tiling.

    Parameters
    ----------
    name
        One of :data:`MESHES`: a unit square ``"plane"`` (z = 0, normal +z), a
        ``"sphere"`` (radius 0.5), a ``"cylinder"`` (open, radius 0.35) or a ``"cloth"``
        (a square sheet draped over a round table in folds).

    Raises
    ------
    ValueError
        For any other name.
    """
    if name == "plane":
        nu = nv = 2
        u, v = np.meshgrid(np.linspace(0, 1, nu), np.linspace(0, 1, nv), indexing="xy")
        pts = np.column_stack([u.ravel() - 0.5, v.ravel() - 0.5, np.zeros(u.size)])
        rep = (1.0, 1.0)
    elif name == "sphere":
        nu, nv = 97, 49
        u, v = np.meshgrid(np.linspace(0, 1, nu), np.linspace(0, 1, nv), indexing="xy")
        ph, th = 2 * np.pi * u, np.pi * (1 - v)
        pts = 0.5 * np.column_stack([(np.sin(th) * np.cos(ph)).ravel(),
                                     (np.sin(th) * np.sin(ph)).ravel(), np.cos(th).ravel()])
        rep = (4.0, 2.0)
    elif name == "cylinder":
        nu, nv = 97, 9
        u, v = np.meshgrid(np.linspace(0, 1, nu), np.linspace(0, 1, nv), indexing="xy")
        ph = 2 * np.pi * u
        pts = np.column_stack([0.35 * np.cos(ph).ravel(), 0.35 * np.sin(ph).ravel(),
                               (v - 0.5).ravel()])
        rep = (3.0, 1.5)
    elif name == "cloth":
        nu = nv = 65
        u, v = np.meshgrid(np.linspace(0, 1, nu), np.linspace(0, 1, nv), indexing="xy")
        x, y = u - 0.5, v - 0.5
        r = np.hypot(x, y)
        # a sheet draped over a round table: flat top, folds hanging beyond the rim
        drop = np.clip(r - 0.22, 0, None)
        folds = 0.04 * np.sin(9 * np.arctan2(y, x)) * np.clip(drop / 0.28, 0, 1)
        z = -1.3 * drop + folds
        shrink = 1 - 0.45 * np.clip(drop / 0.28, 0, 1)
        pts = np.column_stack([(x * shrink).ravel(), (y * shrink).ravel(), z.ravel()])
        rep = (2.0, 2.0)
    else:
        raise ValueError(f"unknown mesh {name!r}; choose one of {', '.join(MESHES)}")
    return _grid(pts, u, v, nu, nv, rep)


def bake_mesh(mesh: Mesh, size: tuple[int, int], material: tuple[int, int], *,
              normals: ArrayLike | None = None, repeat: tuple[float, float] | None = None
              ) -> Surface:
    """:func:`bake` for a :class:`Mesh` (its own ``repeat`` unless given)."""
    return bake(mesh.points, mesh.triangles, mesh.uv, size, material, normals=normals,
                repeat=mesh.repeat if repeat is None else repeat)


def _vertex_normals(p: NDArray[np.float64], tri: NDArray[np.intp]) -> NDArray[np.float64]:
    fn = np.cross(p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]])  # area-weighted
    out = np.zeros_like(p)
    for k in range(3):
        np.add.at(out, tri[:, k], fn)
    return _normalize_rows(out)


def _vertex_tangents(p: NDArray[np.float64], tri: NDArray[np.intp], uv: NDArray[np.float64]
                     ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Per-vertex ``dP/du`` and ``dP/dv`` (area-weighted over the adjacent triangles)."""
    e1, e2 = p[tri[:, 1]] - p[tri[:, 0]], p[tri[:, 2]] - p[tri[:, 0]]
    d1, d2 = uv[tri[:, 1]] - uv[tri[:, 0]], uv[tri[:, 2]] - uv[tri[:, 0]]
    det = d1[:, 0] * d2[:, 1] - d2[:, 0] * d1[:, 1]
    area = 0.5 * np.linalg.norm(np.cross(e1, e2), axis=1)
    ok = (np.abs(det) > 1e-14) & (area > 0)
    inv = np.where(ok, 1.0 / np.where(ok, det, 1.0), 0.0)[:, None]
    tu = (e1 * d2[:, 1:2] - e2 * d1[:, 1:2]) * inv
    tv = (e2 * d1[:, 0:1] - e1 * d2[:, 0:1]) * inv
    w = area[:, None]
    tu, tv = _normalize_rows(tu) * w, _normalize_rows(tv) * w
    out_u, out_v = np.zeros_like(p), np.zeros_like(p)
    for k in range(3):
        np.add.at(out_u, tri[:, k], tu)
        np.add.at(out_v, tri[:, k], tv)
    return out_u, out_v


def _raster(tx: NDArray[np.float64], ty: NDArray[np.float64], size: tuple[int, int],
            max_samples: int, what: str
            ) -> tuple[NDArray[np.intp], NDArray[np.intp], NDArray[np.intp], NDArray[np.float64]]:
    """The grid points (integer ``(row, column)`` in ``size``) inside each triangle.

    ``tx``, ``ty``: ``(T, 3)`` vertex columns and rows in grid units (point ``(r, c)`` at
    ``(c, r)``). Returns the triangle, row, column and ``(n, 3)`` barycentric weights of
    every covered point, in triangle order (a point shared by triangles appears once per
    triangle).

    Raises
    ------
    ValueError
        When the triangles' bounding boxes hold more than ``max_samples`` points.
    """
    h, w = size
    c0 = np.clip(np.ceil(tx.min(1) - 1e-9), 0, w - 1).astype(np.intp)
    c1 = np.clip(np.floor(tx.max(1) + 1e-9), -1, w - 1).astype(np.intp)
    r0 = np.clip(np.ceil(ty.min(1) - 1e-9), 0, h - 1).astype(np.intp)
    r1 = np.clip(np.floor(ty.max(1) + 1e-9), -1, h - 1).astype(np.intp)
    bw = np.maximum(c1 - c0 + 1, 0)
    bh = np.maximum(r1 - r0 + 1, 0)
    counts = bw * bh
    total = int(counts.sum())
    if total > max_samples:
        raise ValueError(f"the mesh's triangles cover {total:,} {what} candidates, more than "
                         f"{max_samples:,}; use a smaller {'atlas' if what == 'texel' else what}")
    tid = np.repeat(np.arange(tx.shape[0]), counts)
    k = np.arange(total) - np.repeat(np.cumsum(counts) - counts, counts)
    cc = c0[tid] + k % np.maximum(bw[tid], 1)
    rr = r0[tid] + k // np.maximum(bw[tid], 1)
    ax, ay = tx[tid, 0], ty[tid, 0]
    e1x, e1y = tx[tid, 1] - ax, ty[tid, 1] - ay
    e2x, e2y = tx[tid, 2] - ax, ty[tid, 2] - ay
    den = e1x * e2y - e2x * e1y
    qx, qy = cc - ax, rr - ay
    safe = np.where(np.abs(den) > 1e-12, den, np.inf)
    l1 = (qx * e2y - e2x * qy) / safe
    l2 = (e1x * qy - qx * e1y) / safe
    l0 = 1.0 - l1 - l2
    tol = -1e-9
    inside = np.flatnonzero((np.abs(den) > 1e-12) & (l0 >= tol) & (l1 >= tol) & (l2 >= tol))
    return (tid[inside], rr[inside], cc[inside],
            np.stack([l0[inside], l1[inside], l2[inside]], 1))


def _pixels(sx: NDArray[np.float64], sy: NDArray[np.float64], size: tuple[int, int]
            ) -> tuple[NDArray[np.float64], NDArray[np.float64]]:
    """Screen coordinates (:meth:`Camera.project`) as ``(column, row)`` of a ``size`` grid
    (pixel centres at integers, row 0 at the top)."""
    h, w = size
    return (sx + 1.0) * 0.5 * w - 0.5, (1.0 - sy) * 0.5 * h - 0.5


def depth_buffer(camera: Camera, points: ArrayLike, triangles: ArrayLike, rows: int = 256,
                 max_samples: int = 1 << 23) -> NDArray[np.float64] | None:
    """The nearest depth of a triangle mesh per pixel of a ``rows``-high view of ``camera``.

    The buffer has ``rows`` rows and ``round(rows * aspect)`` columns; a pixel holds the
    smallest :meth:`Camera.project` depth of the triangles covering its centre (``inf``
    where none does). Depth is interpolated exactly across a triangle (``1 / depth``
    is linear on the screen of a perspective camera). Triangles reaching behind a
    perspective camera or outside its clipping range are left out, so the buffer never
    claims a surface nearer than the one shown.

    Returns
    -------
    numpy.ndarray or None
        ``(rows, columns)`` float64, or ``None`` when the mesh would need more than
        ``max_samples`` pixel candidates (a triangle filling the view many times over).
    """
    p = np.asarray(points, dtype=_F)
    tri = np.asarray(triangles, dtype=np.intp)
    h = max(1, int(rows))
    w = max(1, round(h * camera.aspect))
    sx, sy, z = camera.project(p)
    tz = z[tri]
    ok = np.ones(tri.shape[0], bool) if camera.parallel else (tz > 1e-9).all(axis=1)
    if camera.clipping is not None:
        near, far = camera.clipping
        ok &= ((tz >= near) & (tz <= far)).all(axis=1)
    tri, tz = tri[ok], tz[ok]
    col, row = _pixels(sx, sy, (h, w))
    try:
        tid, rr, cc, bary = _raster(col[tri], row[tri], (h, w), max_samples, "pixel")
    except ValueError:
        return None
    zt = tz[tid]
    if camera.parallel:
        depth = np.einsum("kj,kj->k", bary, zt)
    else:
        depth = 1.0 / np.einsum("kj,kj->k", bary, 1.0 / zt)
    buf = np.full(h * w, np.inf)
    np.minimum.at(buf, rr * w + cc, depth)
    return buf.reshape(h, w)


def _unoccluded(surface: Surface, camera: Camera, idx: NDArray[np.intp], rows: int
                ) -> NDArray[np.bool_]:
    """Which samples ``idx`` of ``surface`` no nearer part of its mesh hides (conservative).

    A sample is hidden only when it lies behind the depth buffer at every pixel within
    one of its own (the farthest of the 3 x 3 neighbourhood, plus a relative 1e-3), so
    silhouettes and pixel-size slopes never hide a texel the view shows.
    """
    keep = np.ones(idx.size, bool)
    if surface.occluders is None or idx.size == 0:
        return keep
    buf = depth_buffer(camera, *surface.occluders, rows=rows)
    if buf is None:
        return keep
    h, w = buf.shape
    pad = np.pad(buf, 1, constant_values=np.inf)
    far = pad[:h, :w].copy()
    for dr in range(3):
        for dc in range(3):
            np.maximum(far, pad[dr:dr + h, dc:dc + w], out=far)
    sx, sy, z = camera.project(surface.position[idx].astype(_F))
    col, row = _pixels(sx, sy, (h, w))
    c = np.clip(np.rint(col), 0, w - 1).astype(np.intp)
    r = np.clip(np.rint(row), 0, h - 1).astype(np.intp)
    limit = far[r, c]
    return z <= limit + 1e-3 * np.abs(limit) + 1e-9


def bake(points: ArrayLike, triangles: ArrayLike, uv: ArrayLike, size: tuple[int, int],
         material: tuple[int, int], *, normals: ArrayLike | None = None,
         repeat: tuple[float, float] = (1.0, 1.0), max_samples: int = 1 << 23) -> Surface:
    """Rasterise a triangle mesh into a texture atlas: one surface sample per covered texel.

    Parameters
    ----------
    points
        ``(P, 3)`` vertex positions.
    triangles
        ``(T, 3)`` vertex indices (counter-clockwise in ``uv`` seen from outside when
        ``normals`` is not given).
    uv
        ``(P, 2)`` texture coordinates in ``[0, 1]``, a layout without overlaps (each
        atlas texel is one surface point; where triangles overlap the first one wins).
    size
        Atlas ``(H, W)`` texels.
    material
        ``(X, Y)`` texels of the BTF.
    normals
        ``(P, 3)`` vertex normals (default: area-weighted face normals).
    repeat
        Tiles of the material across the atlas along ``u`` and ``v``.
    max_samples
        Refuse meshes whose triangles' texel boxes add up to more candidates.

    Returns
    -------
    Surface

    Raises
    ------
    ValueError
        Mis-shaped or non-finite input, texture coordinates outside ``[0, 1]``,
        a non-positive size, or a mesh too finely tessellated for ``max_samples``.
    """
    p = np.asarray(points, dtype=_F)
    tri = np.asarray(triangles)
    t = np.asarray(uv, dtype=_F)
    if p.ndim != 2 or p.shape[1] != 3 or p.shape[0] == 0:
        raise ValueError(f"points must be (P, 3), got {p.shape}")
    if tri.ndim != 2 or tri.shape[1] != 3 or tri.shape[0] == 0 or not np.issubdtype(
            tri.dtype, np.integer):
        raise ValueError(f"triangles must be a non-empty (T, 3) integer array, got "
                         f"{tri.shape} {tri.dtype}")
    tri = tri.astype(np.intp)
    if tri.min() < 0 or tri.max() >= p.shape[0]:
        raise ValueError(f"triangle vertex indices must lie in 0..{p.shape[0] - 1}")
    if t.shape != (p.shape[0], 2):
        raise ValueError(f"uv must be (P, 2) = ({p.shape[0]}, 2), got {t.shape}")
    if not (np.isfinite(p).all() and np.isfinite(t).all()):
        raise ValueError("points and uv must be finite")
    if t.min() < -1e-6 or t.max() > 1 + 1e-6:
        raise ValueError(f"texture coordinates must lie in [0, 1] (got {t.min():.3g} .. "
                         f"{t.max():.3g}); scale them or use repeat= to tile the material")
    h, w = (int(s) for s in size)
    mx, my = (int(s) for s in material)
    if min(h, w, mx, my) < 1:
        raise ValueError(f"atlas size {size} and material {material} must be positive")
    nrm = _vertex_normals(p, tri) if normals is None else np.asarray(normals, dtype=_F)
    if nrm.shape != p.shape:
        raise ValueError(f"normals must be (P, 3) like points, got {nrm.shape}")
    nrm = _normalize_rows(nrm)
    tan_u, tan_v = _vertex_tangents(p, tri, t)

    # texel-centre coordinates: column c at u = (c + .5) / W, row r at v = 1 - (r + .5) / H
    px = t[:, 0] * w - 0.5
    py = (1.0 - t[:, 1]) * h - 0.5
    tid, rr, cc, bary = _raster(px[tri], py[tri], (h, w), max_samples, "texel")
    first = np.unique(rr * w + cc, return_index=True)[1]  # where triangles overlap: the first
    tid, rr, cc, bary = tid[first], rr[first], cc[first], bary[first]
    vid = tri[tid]  # (K, 3)

    def interp(a: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.einsum("kj,kjd->kd", bary, a[vid])

    pos = interp(p)
    n = _normalize_rows(interp(nrm))
    tu = interp(tan_u)
    tu -= np.sum(tu * n, axis=1, keepdims=True) * n
    bad = np.linalg.norm(tu, axis=1) < 1e-9
    if bad.any():  # degenerate parametrisation (a pole): any tangent perpendicular to n
        helper = np.where(np.abs(n[bad, 0:1]) < 0.9, [[1.0, 0, 0]], [[0, 1.0, 0]])
        tu[bad] = np.cross(n[bad], helper)
    tu = _normalize_rows(tu)
    b = np.cross(n, tu)
    mirrored = np.sum(b * interp(tan_v), axis=1) < 0
    b[mirrored] *= -1
    muv = interp(t) * np.asarray(repeat, _F)
    xs = np.floor(muv[:, 0] * mx).astype(np.intp) % mx
    ys = np.floor(muv[:, 1] * my).astype(np.intp) % my
    f32 = np.float32  # frames are computed in float32: ample for directions, half the traffic
    return Surface((h, w), (mx, my), (rr * w + cc).astype(np.intp),
                   np.stack([xs, ys], 1), pos.astype(f32), n.astype(f32), tu.astype(f32),
                   b.astype(f32), occluders=(p.astype(f32), tri))


@dataclass(eq=False)
class Plan:
    """The decoder queries one frame needs (see :func:`plan`).

    Attributes
    ----------
    queries
        ``(U, 5)`` distinct ``(x, y, 0, v, l)`` indices (colour column 0), sorted by
        ``(v, l)`` then texel, so queries sharing a direction pair are adjacent.
    target, source, weight
        For every (texel, direction-pair) contribution: the flat atlas index it adds
        to, the row of ``queries`` it uses and its weight (direction blend times
        light fade).
    visible
        Flat atlas indices of the visible (decoded or unlit) texels.
    covered
        Flat atlas indices the mesh covers (visible or not).
    shape
        Atlas ``(H, W)``.
    stats
        ``texels_visible``, ``texels_occluded`` (facing the camera but hidden by
        the depth test), ``texels_lit``, ``queries``, ``pairs`` (distinct ``(v, l)``),
        ``texels_distinct`` (distinct BTF texels), ``plan_ms``.
    """

    queries: NDArray[np.intp]
    target: NDArray[np.intp]
    source: NDArray[np.intp]
    weight: NDArray[np.float32]
    visible: NDArray[np.intp]
    covered: NDArray[np.intp]
    shape: tuple[int, int]
    stats: dict[str, float] = field(default_factory=dict)


def _map(dirs: Directions, local: NDArray[np.floating], mode: Mode, k: int, sharpness: float
         ) -> tuple[NDArray[np.intp], NDArray[np.float64]]:
    q = _normalize_rows(local.astype(np.float32))
    cos = q @ dirs.vectors.T.astype(np.float32)  # float32: the same choices, half the traffic
    if mode == "nearest":  # Directions.nearest
        return np.argmax(cos, axis=1).reshape(-1, 1), np.ones((local.shape[0], 1))
    k = max(1, min(int(k), len(dirs)))
    if k > 4:
        return dirs.nearest_k(local, k, sharpness=sharpness)
    # Directions.nearest_k by k rounds of argmax (much faster than argpartition for small k)
    rows = np.arange(cos.shape[0])
    idx = np.empty((cos.shape[0], k), np.intp)
    best = np.empty((cos.shape[0], k), np.float64)
    for j in range(k):
        idx[:, j] = np.argmax(cos, axis=1)
        best[:, j] = cos[rows, idx[:, j]]
        cos[rows, idx[:, j]] = -np.inf
    w = np.exp(sharpness * (best - 1.0))
    return idx, w / w.sum(axis=1, keepdims=True)


def plan(surface: Surface, camera: Camera, light: Light, views: Directions,
         lights: Directions, *, mode: Mode = "nearest", k: int = 3, sharpness: float = 80.0,
         beyond: Beyond = "fade", encoding: str = "srgb8", horizon: float = 0.05,
         depth: int | None = 128) -> Plan:
    """Which ``(x, y, v, l)`` to decode for the visible texels of one frame, and how to blend.

    Parameters
    ----------
    surface
        From :func:`bake`.
    camera, light
        The frame's camera and light (world coordinates).
    views, lights
        The BTF's sampled directions.
    mode
        ``"nearest"``: the nearest sampled view and light (exact slices for sampled
        directions); ``"interpolated"``: the ``k`` nearest of each, weights
        ``exp(sharpness (cos - 1))`` normalised (:meth:`Directions.nearest_k`), all
        ``k * k`` pairs with the product weight.
    beyond
        Lights beyond :data:`MAX_THETA`: ``"fade"`` or ``"clamp"`` (see the module notes).
    encoding
        ``"srgb8"`` or ``"linear"``: how the fade is applied to decoded values.
    horizon
        Texels with ``n . w_view > -horizon`` count as facing the camera (a small
        allowance keeps silhouettes closed); their view is clamped.
    depth
        Rows of the depth buffer that hides texels other parts of the mesh cover
        (:func:`depth_buffer`; conservative, see the module notes); ``None`` or 0: no
        depth test (also when ``surface.occluders`` is ``None``).

    Returns
    -------
    Plan
    """
    if mode not in ("nearest", "interpolated"):
        raise ValueError(f"mode must be 'nearest' or 'interpolated', got {mode!r}")
    if beyond not in ("fade", "clamp"):
        raise ValueError(f"beyond must be 'fade' or 'clamp', got {beyond!r}")
    if encoding not in ("srgb8", "linear"):
        raise ValueError(f"encoding must be 'srgb8' or 'linear', got {encoding!r}")
    t0 = time.perf_counter()
    pos = surface.position
    wv = camera.to_surface(pos)
    cos_v = np.einsum("ij,ij->i", wv, surface.normal)
    vis = np.flatnonzero((cos_v > -horizon) & camera.in_view(pos))
    facing = vis.size
    if depth:
        vis = vis[_unoccluded(surface, camera, vis, int(depth))]
    frame = (surface.tangent[vis], surface.bitangent[vis], surface.normal[vis])

    def local(w: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.stack([np.einsum("ij,ij->i", w, e) for e in frame], axis=1)

    lv = local(wv[vis])
    lv[:, 2] = np.maximum(lv[:, 2], 1e-6)  # a view just past the horizon is clamped
    ll = local(light.to_light(pos[vis]))
    cos_l = ll[:, 2]
    lit = cos_l > 0
    fade = np.ones(vis.size, np.float32)
    if beyond == "fade":
        c75 = math.cos(math.radians(MAX_THETA))
        fade = np.where(cos_l >= c75 * (1 - 1e-6), 1.0, np.clip(cos_l / c75, 0.0, 1.0))
        if encoding == "srgb8":
            fade = fade ** (1 / 2.2)
    li = np.flatnonzero(lit)
    vi, vw = _map(views, lv[li], mode, k, sharpness)
    lj, lw = _map(lights, ll[li], mode, k, sharpness)
    kv, kl = vi.shape[1], lj.shape[1]
    if kv == kl == 1:  # nearest: one contribution per lit texel
        rows, v_idx, l_idx, wgt = li, vi[:, 0], lj[:, 0], fade[li]
    else:  # every (texel, view choice, light choice) contribution
        v_idx = np.repeat(vi, kl, axis=1).reshape(-1)
        l_idx = np.tile(lj, (1, kv)).reshape(-1)
        wgt = (np.repeat(vw, kl, axis=1) * np.tile(lw, (1, kv))).reshape(-1)
        rows = np.repeat(li, kv * kl)
        wgt = wgt * fade[li].repeat(kv * kl)
    keep = wgt > 1e-6
    if not keep.all():
        rows, v_idx, l_idx, wgt = rows[keep], v_idx[keep], l_idx[keep], wgt[keep]
    xy = surface.texel[vis[rows]]
    mx, my = surface.material
    nl = len(lights)
    key = (((v_idx.astype(np.int64) * nl + l_idx) * mx + xy[:, 0]) * my + xy[:, 1])
    uniq, inv = np.unique(key, return_inverse=True)
    y_ = uniq % my
    rest = uniq // my
    x_ = rest % mx
    rest //= mx
    queries = np.stack([x_, y_, np.zeros_like(x_), rest // nl, rest % nl], 1).astype(np.intp)
    pairs = np.unique(rest).size
    p = Plan(queries=queries, target=surface.atlas[vis[rows]], source=inv.astype(np.intp),
             weight=wgt.astype(np.float32), visible=surface.atlas[vis],
             covered=surface.atlas, shape=surface.shape)
    p.stats = {"texels_visible": int(vis.size), "texels_occluded": int(facing - vis.size),
               "texels_lit": int(li.size),
               "queries": int(uniq.size), "pairs": int(pairs),
               "texels_distinct": int(np.unique(x_ * my + y_).size),
               "plan_ms": 1e3 * (time.perf_counter() - t0)}
    return p


def prepare(source: Decomposition | np.ndarray, max_bytes: int = 256 * 2**20,
            queries: int = 20_000) -> float:
    """Get a decoder ready for frames: build what :meth:`~Decomposition.grouped_fibers` reuses.

    A tensor train answers a frame with one row per query of the product of its
    cores outside the grouped (colour, view, light) end - for a BTF in order
    x, y, c, v, l the ``(x, y)`` prefix, ``X * Y * R`` values. Those rows cost
    ``R_1 * R`` multiply-adds each when computed per query; cached once they are a
    gather. This raises the train's :attr:`~ttcore.TensorTrain.cache_limit` so that
    product fits when it takes at most ``max_bytes`` (float32), and builds it. Other
    decoders are warmed with a small query (upcasts, layouts).

    Returns
    -------
    float
        Seconds spent.
    """
    t0 = time.perf_counter()
    if not isinstance(source, Decomposition):
        return 0.0
    from .decompositions.tt import TensorTrain

    if isinstance(source, TensorTrain):
        cores = source.cores
        dims = [c.shape[1] for c in cores]
        pos = [source.order.index(a) for a in (2, 3, 4)] if source.ndim == 5 else []
        if sorted(pos) == [2, 3, 4]:  # the grouped end is the suffix: cache the prefix
            need = math.prod(dims[:2]) * cores[1].shape[2]
        elif sorted(pos) == [0, 1, 2]:  # ... or the prefix: cache the suffix
            need = math.prod(dims[3:]) * cores[3].shape[0]
        else:
            need = 0
        if need and need * 4 <= max_bytes:
            source.cache_limit = max(source.cache_limit, need)
    idx = np.zeros((queries, source.ndim), dtype=np.intp)
    rng = np.random.default_rng(0)
    for a, n in enumerate(source.shape):
        idx[:, a] = rng.integers(0, n, queries)
    idx[:, 3:] = idx[: 1, 3:]  # one shared (v, l): the grouped path
    source.grouped_fibers(idx, axis=2, by=(3, 4))
    return time.perf_counter() - t0


def decode(p: Plan, source: Decomposition | np.ndarray, colour_axis: int = 2) -> np.ndarray:
    """Colours ``(U, C)`` float32 of the plan's queries.

    Parameters
    ----------
    source
        A decoder in BTF axis order ``(x, y, c, v, l)`` (asked through
        :meth:`~ttcore.Decomposition.grouped_fibers`, grouped by view and light), or
        the dense ``(X, Y, C, V, L)`` BTF array itself (gathered; for the original).
    """
    q = p.queries
    if isinstance(source, Decomposition):
        if q.shape[0] == 0:
            return np.zeros((0, source.shape[colour_axis]), np.float32)
        out = source.grouped_fibers(q, axis=colour_axis, by=(3, 4))
        return np.asarray(out, dtype=np.float32)
    data = np.asarray(source)
    if data.ndim != 5:
        raise ValueError(f"a dense BTF source must be (X, Y, C, V, L), got {data.shape}")
    return np.asarray(data[q[:, 0], q[:, 1], :, q[:, 3], q[:, 4]], dtype=np.float32)


def compose(p: Plan, colours: np.ndarray, fill: Sequence[float] | float = 0.0,
            background: Sequence[float] | float | None = None) -> np.ndarray:
    """Blend decoded ``colours`` (U, C) into the ``(H, W, C)`` float32 atlas image.

    Visible texels get their blend (black where the light is below the horizon),
    covered but hidden texels ``fill``, texels no triangle covers ``background``
    (default: ``fill``).
    """
    h, w = p.shape
    c = colours.shape[1]
    out = np.empty((h * w, c), np.float32)
    out[:] = np.asarray(fill if background is None else background, np.float32)
    out[p.covered] = np.asarray(fill, np.float32)
    out[p.visible] = 0.0
    if p.target.size:
        vals = colours[p.source] * p.weight[:, None]
        for ch in range(c):
            acc = np.bincount(p.target, weights=vals[:, ch], minlength=h * w)
            np.add(out[:, ch], acc.astype(np.float32), out=out[:, ch])
    return out.reshape(h, w, c)


@dataclass(eq=False)
class Frame:
    """One rendered atlas image and what it cost."""

    image: np.ndarray
    plan: Plan
    decode_ms: float
    compose_ms: float

    @property
    def texels(self) -> int:
        """Queries decoded: distinct ``(x, y, v, l)`` (one texel with all colours each)."""
        return int(self.plan.queries.shape[0])

    @property
    def ms(self) -> float:
        """Milliseconds for planning, decoding and composing."""
        return float(self.plan.stats.get("plan_ms", 0.0) + self.decode_ms + self.compose_ms)


def render(surface: Surface, source: Decomposition | np.ndarray, camera: Camera,
           light: Light, views: Directions, lights: Directions, *,
           frame_plan: Plan | None = None, fill: Sequence[float] | float = 0.0,
           **plan_options: object) -> Frame:
    """Plan (unless ``frame_plan`` is given), decode and compose one frame for ``source``.

    ``plan_options`` go to :func:`plan` (``mode``, ``k``, ``sharpness``, ``beyond``,
    ``encoding``, ``horizon``). Pass the same ``frame_plan`` to render several
    decoders of one scene.
    """
    p = frame_plan if frame_plan is not None else plan(surface, camera, light, views, lights,
                                                       **plan_options)  # type: ignore[arg-type]
    t0 = time.perf_counter()
    colours = decode(p, source)
    t1 = time.perf_counter()
    img = compose(p, colours, fill)
    t2 = time.perf_counter()
    log.debug("frame: %d queries, %d pairs, decode %.1f ms", p.queries.shape[0],
              p.stats.get("pairs", 0), 1e3 * (t1 - t0))
    return Frame(img, p, 1e3 * (t1 - t0), 1e3 * (t2 - t1))
