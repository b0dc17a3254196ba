"""The 3-D view: textured meshes in linked side-by-side viewports, behind a small interface.

:class:`Scene` drives any pyvista plotter with a ``(1, 4)`` subplot grid, so the same
code runs in the window (a ``pyvistaqt.QtInteractor``) and in tests or scripts (an
off-screen ``pyvista.Plotter``). The GUI thread calls it only with ready arrays: workers
decode slices, the scene just uploads them as textures. The later scene mode (issue 9)
replaces what computes the texture (per-texel directions on the mesh), not this upload path.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, Literal, Protocol

import numpy as np
import pyvista as pv

__all__ = ["MESHES", "SLOTS", "Scene", "SceneView", "make_mesh"]

log = logging.getLogger(__name__)

#: Viewport slots, left to right in the side-by-side layout.
SLOTS: tuple[str, ...] = ("original", "tt", "tucker", "error")
SLOT_TITLES = {"original": "Original", "tt": "TT", "tucker": "N-SVD (Tucker)",
               "error": "Error map"}
MeshName = Literal["plane", "sphere", "cylinder", "cloth"]
MESHES: tuple[str, ...] = ("plane", "sphere", "cylinder", "cloth")
Layout = Literal["compare", "original", "tt", "tucker", "error"]


class SceneView(Protocol):
    """What the window needs from a 3-D view."""

    def set_mesh(self, name: str) -> None: ...
    def set_layout(self, layout: str) -> None: ...
    def set_texture(self, slot: str, rgb: np.ndarray | None, caption: str = "") -> None: ...
    def render(self) -> None: ...
    def image(self) -> np.ndarray: ...
    def close(self) -> None: ...


def _grid(points: np.ndarray, uv: np.ndarray, nu: int, nv: int) -> pv.PolyData:
    """A quad mesh from (nu*nv, 3) points and (nu*nv, 2) texture coordinates (u fastest)."""
    i, j = np.meshgrid(np.arange(nu - 1), np.arange(nv - 1), indexing="xy")
    a = (j * nu + i).ravel()
    faces = np.column_stack([np.full(a.size, 4), a, a + 1, a + 1 + nu, a + nu]).ravel()
    mesh = pv.PolyData(points.astype(np.float32), faces)
    mesh.active_texture_coordinates = uv.astype(np.float32)
    return mesh.compute_normals(auto_orient_normals=False, split_vertices=False,
                                consistent_normals=False)


def make_mesh(name: str, repeat: tuple[float, float] | None = None) -> pv.PolyData:
    """A mesh with texture coordinates (and normals) for showing a BTF slice.

    Parameters
    ----------
    name
        ``"plane"`` (unit square, texture once), ``"sphere"``, ``"cylinder"`` or ``"cloth"``
        (a square sheet draped in folds); the curved ones tile the texture.
    repeat
        Texture tiles along u and v (default depends on the mesh).
    """
    if name == "plane":
        nu = nv = 2
        u, v = np.meshgrid(np.linspace(0, 1, nu), np.linspace(0, 1, nv), indexing="xy")
        pts = np.column_stack([u.ravel() - 0.5, v.ravel() - 0.5, np.zeros(u.size)])
        ru, rv = repeat or (1, 1)
    elif name == "sphere":
        nu, nv = 97, 49
        u, v = np.meshgrid(np.linspace(0, 1, nu), np.linspace(0, 1, nv), indexing="xy")
        ph, th = 2 * np.pi * u, np.pi * (1 - v)
        pts = 0.5 * np.column_stack([(np.sin(th) * np.cos(ph)).ravel(),
                                     (np.sin(th) * np.sin(ph)).ravel(), np.cos(th).ravel()])
        ru, rv = repeat or (4, 2)
    elif name == "cylinder":
        nu, nv = 97, 9
        u, v = np.meshgrid(np.linspace(0, 1, nu), np.linspace(0, 1, nv), indexing="xy")
        ph = 2 * np.pi * u
        pts = np.column_stack([0.35 * np.cos(ph).ravel(), 0.35 * np.sin(ph).ravel(),
                               (v - 0.5).ravel()])
        ru, rv = repeat or (3, 1.5)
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
        ru, rv = repeat or (2, 2)
    else:
        raise ValueError(f"unknown mesh {name!r}; choose one of {', '.join(MESHES)}")
    uv = np.column_stack([u.ravel() * ru, v.ravel() * rv])
    return _grid(pts, uv, nu, nv)


class Scene:
    """Textured meshes in the four linked viewports of a ``(1, 4)`` pyvista plotter.

    Parameters
    ----------
    plotter
        A ``pyvista.Plotter`` or ``pyvistaqt.QtInteractor`` created with ``shape=(1, 4)``.
    """

    def __init__(self, plotter: Any) -> None:
        self.plotter = plotter
        self._mesh_name = "plane"
        self._mesh = make_mesh("plane")
        self._textures: dict[str, pv.Texture | None] = dict.fromkeys(SLOTS)
        self._captions: dict[str, str] = dict.fromkeys(SLOTS, "")
        self._actors: dict[str, Any] = {}
        self._texts: dict[str, Any] = {}
        self._layout: str = "compare"
        self._mesh_name = "plane"
        self.on_rendered: Callable[[], None] | None = None
        plotter.set_background("white")
        for k, slot in enumerate(SLOTS):
            plotter.subplot(0, k)
            self._add(slot)
        plotter.link_views()
        self._reset_camera()
        self.set_layout("compare")

    # ---- interface -------------------------------------------------------------------
    @property
    def mesh_name(self) -> str:
        return self._mesh_name

    @property
    def mesh(self) -> pv.PolyData:
        """The shown mesh (points, normals, texture coordinates), shared by all viewports."""
        return self._mesh

    @property
    def layout(self) -> str:
        return self._layout

    def set_mesh(self, name: str) -> None:
        """Show ``name`` (see :data:`MESHES`) in every viewport, keeping the textures."""
        self._mesh = make_mesh(name)
        self._mesh_name = name
        for k, slot in enumerate(SLOTS):
            self.plotter.subplot(0, k)
            self.plotter.remove_actor(self._actors.pop(slot), render=False)
            self._add(slot)
        self._reset_camera()
        self.render()

    def set_layout(self, layout: str) -> None:
        """``"compare"``: four viewports side by side; a slot name: that viewport alone."""
        if layout != "compare" and layout not in SLOTS:
            raise ValueError(f"unknown layout {layout!r}")
        self._layout = layout
        n = len(SLOTS)
        for k, slot in enumerate(SLOTS):
            ren = self.plotter.renderers[k]
            if layout == "compare":
                ren.SetViewport(k / n, 0.0, (k + 1) / n, 1.0)
                ren.SetDraw(True)
            elif slot == layout:
                ren.SetViewport(0.0, 0.0, 1.0, 1.0)
                ren.SetDraw(True)
            else:
                ren.SetViewport(0.0, 0.0, 0.001, 0.001)
                ren.SetDraw(False)
        self.fit_camera()
        self.render()

    def set_texture(self, slot: str, rgb: np.ndarray | None, caption: str = "") -> None:
        """Upload a (Y, X, 3) uint8 image as ``slot``'s texture (None: blank grey mesh)."""
        if slot not in SLOTS:
            raise ValueError(f"unknown slot {slot!r}")
        tex = None
        if rgb is not None:
            a = np.ascontiguousarray(rgb)
            if a.ndim != 3 or a.shape[2] not in (3, 4) or a.dtype != np.uint8:
                raise ValueError(f"a texture must be (Y, X, 3) uint8, got {a.shape} {a.dtype}")
            tex = pv.Texture(a)
            tex.repeat = True
            tex.interpolate = False
        self._textures[slot] = tex
        self._captions[slot] = caption
        actor = self._actors[slot]
        if tex is None:
            actor.texture = None
            actor.prop.color = (0.8, 0.8, 0.8)
        else:
            actor.texture = tex
            actor.prop.color = (1.0, 1.0, 1.0)
        self._set_caption(slot)

    def texture_image(self, slot: str) -> np.ndarray | None:
        """The image last uploaded to ``slot`` (as VTK holds it), for tests."""
        tex = self._textures[slot]
        return None if tex is None else tex.to_array()

    def render(self) -> None:
        self.plotter.render()
        if self.on_rendered is not None:
            self.on_rendered()

    def image(self) -> np.ndarray:
        """The rendered frame as (H, W, 3) uint8."""
        self.plotter.render()
        return np.asarray(self.plotter.screenshot(None, return_img=True))

    def slot_image(self, slot: str) -> np.ndarray:
        """The rendered pixels of one viewport (in the compare layout)."""
        img = self.image()
        h, w = img.shape[:2]
        k = SLOTS.index(slot)
        if self._layout != "compare":
            return img if slot == self._layout else img[:0]
        return img[:, k * w // len(SLOTS):(k + 1) * w // len(SLOTS)]

    def save_screenshot(self, path: str) -> None:
        self.plotter.render()
        self.plotter.screenshot(path)

    def close(self) -> None:
        self.plotter.close()

    # ---- internals -------------------------------------------------------------------
    def _add(self, slot: str) -> None:
        tex = self._textures[slot]
        self._actors[slot] = self.plotter.add_mesh(
            self._mesh, texture=tex, lighting=self._mesh_name != "plane", ambient=0.6,
            diffuse=0.45, specular=0.0, show_edges=False,
            color=(1.0, 1.0, 1.0) if tex is not None else (0.8, 0.8, 0.8),
            name=f"mesh-{slot}", render=False)
        self._set_caption(slot)

    def _set_caption(self, slot: str) -> None:
        k = SLOTS.index(slot)
        self.plotter.subplot(0, k)
        if slot in self._texts:
            self.plotter.remove_actor(self._texts.pop(slot), render=False)
        text = SLOT_TITLES[slot] + (f"\n{self._captions[slot]}" if self._captions[slot] else "")
        if self._textures[slot] is None and slot != "original":
            text += "\n(no result yet)"
        self._texts[slot] = self.plotter.add_text(text, position="upper_left", font_size=8,
                                                  color="black", name=f"text-{slot}")

    def _reset_camera(self) -> None:
        self.plotter.subplot(0, 0)
        cam = self.plotter.renderer.camera
        if self._mesh_name == "plane":
            cam.position, cam.focal_point, cam.up = (0, -0.9, 1.9), (0, 0, 0), (0, 1, 0)
        elif self._mesh_name == "cloth":
            cam.position, cam.focal_point, cam.up = (1.0, -1.3, 1.1), (0, 0, -0.25), (0, 0, 1)
        else:
            cam.position, cam.focal_point, cam.up = (0, -2.2, 0.9), (0, 0, 0), (0, 0, 1)
        self.fit_camera()

    def fit_camera(self) -> None:
        """Fit the mesh into its viewport (VTK accounts for narrow viewports), keeping the angle."""
        ren = self.plotter.renderers[0]
        ren.reset_camera()
        # the bounding sphere VTK fits is larger than these shapes' outlines
        ren.camera.Dolly({"sphere": 1.45, "cylinder": 1.15, "cloth": 1.15}.get(self._mesh_name,
                                                                              1.1))
        ren.reset_camera_clipping_range()
