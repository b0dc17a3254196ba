"""The 3-D view: textured meshes in linked side-by-side viewports, behind a small interface.

:class:`Scene` drives any pyvista plotter with a ``(1, 4)`` subplot grid, so the same
code runs in the window (a ``pyvistaqt.QtInteractor``) and in tests or scripts (an
off-screen ``pyvista.Plotter``). The GUI thread calls it only with ready arrays: workers
decode slices, the scene just uploads them as textures. In scene mode
(:meth:`Scene.set_scene_mode`) the workers render texture atlases per texel with
:mod:`ttcore.render` instead (each visible texel at its own view and light direction);
the mesh then carries its atlas coordinates and VTK's lighting is off (the BTF holds the
shading), and the upload path stays the same.
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from typing import Any, Literal, Protocol

import numpy as np
import pyvista as pv

from ttcore.render import MESHES, builtin_mesh
from ttcore.render import Camera as RCamera
from ttcore.render import Mesh as RMesh

__all__ = ["MESHES", "SLOTS", "Scene", "SceneView", "load_mesh", "make_mesh"]

log = logging.getLogger(__name__)

#: Viewport slots, left to right in the side-by-side layout.
SLOTS: tuple[str, ...] = ("original", "tt", "tucker", "error")
SLOT_TITLES = {"original": "Original", "tt": "TT", "tucker": "N-SVD (Tucker)",
               "error": "Error map"}
MeshName = Literal["plane", "sphere", "cylinder", "cloth"]
Layout = Literal["compare", "original", "tt", "tucker", "error"]


class SceneView(Protocol):
    """What the window needs from a 3-D view."""

    def set_mesh(self, name: str) -> None: ...
    def set_layout(self, layout: str) -> None: ...
    def set_texture(self, slot: str, rgb: np.ndarray | None, caption: str = "") -> None: ...
    def render(self) -> None: ...
    def image(self) -> np.ndarray: ...
    def close(self) -> None: ...


def _polydata(mesh: RMesh, repeat: tuple[float, float]) -> pv.PolyData:
    """A pyvista mesh (quads where the mesh has them) with ``uv * repeat`` and point normals."""
    if mesh.quads is not None:
        cells, n = mesh.quads, 4
    else:
        cells, n = mesh.triangles, 3
    faces = np.column_stack([np.full(len(cells), n), cells]).ravel()
    out = pv.PolyData(np.asarray(mesh.points, np.float32), faces)
    out.active_texture_coordinates = (mesh.uv * np.asarray(repeat)).astype(np.float32)
    return out.compute_normals(auto_orient_normals=False, split_vertices=False,
                               consistent_normals=False)


def make_mesh(name: str, repeat: tuple[float, float] | None = None) -> pv.PolyData:
    """A mesh with texture coordinates (and normals) for showing a BTF slice.

    Parameters
    ----------
    name
        ``"plane"`` (unit square, texture once), ``"sphere"``, ``"cylinder"`` or ``"cloth"``
        (a square sheet draped in folds); the curved ones tile the texture. The geometry
        is :func:`ttcore.render.builtin_mesh`'s.
    repeat
        Texture tiles along u and v (default depends on the mesh; ``(1, 1)`` gives the
        atlas coordinates the scene mode renders into).
    """
    m = builtin_mesh(name)
    return _polydata(m, m.repeat if repeat is None else repeat)


def load_mesh(path: str) -> RMesh:
    """A user's mesh file (anything ``pyvista.read`` opens: OBJ, PLY, VTK, STL, ...).

    It needs texture coordinates in ``[0, 1]`` laid out without overlaps (a UV atlas);
    the material tiles :data:`LOADED_REPEAT` times across it. The mesh is centred and
    scaled to fit a unit cube.

    Raises
    ------
    ValueError
        The file cannot be read, has no surface, or no usable texture coordinates.
    """
    try:
        data = pv.read(path)
    except Exception as exc:  # pyvista/VTK raise many types for unreadable files
        raise ValueError(f"{path}: cannot read this mesh ({exc})") from None
    if isinstance(data, pv.MultiBlock):
        data = data.combine().extract_surface()
    if not isinstance(data, pv.PolyData):
        data = data.extract_surface()
    if data.n_cells == 0 or data.n_points == 0:
        raise ValueError(f"{path}: the file holds no surface")
    tc = data.active_texture_coordinates
    if tc is None:
        raise ValueError(f"{path}: the mesh has no texture coordinates; the scene mode maps "
                         "the material with them (export the mesh with UVs)")
    tri = data.triangulate()
    tc = np.asarray(tri.active_texture_coordinates, dtype=np.float64)
    lo, hi = tc.min(axis=0), tc.max(axis=0)
    if (lo < -1e-6).any() or (hi > 1 + 1e-6).any():
        raise ValueError(f"{path}: texture coordinates span {lo.round(3).tolist()} .. "
                         f"{hi.round(3).tolist()}; the scene mode needs a UV atlas in [0, 1]")
    faces = tri.faces.reshape(-1, 4)
    if (faces[:, 0] != 3).any():
        raise ValueError(f"{path}: triangulating the surface failed")
    pts = np.asarray(tri.points, dtype=np.float64)
    centre = 0.5 * (pts.min(axis=0) + pts.max(axis=0))
    scale = float(np.max(pts.max(axis=0) - pts.min(axis=0))) or 1.0
    return RMesh((pts - centre) / scale, np.clip(tc, 0, 1), faces[:, 1:].astype(np.intp),
                 None, LOADED_REPEAT)


#: Material tiles across a loaded mesh's UV atlas.
LOADED_REPEAT = (2.0, 2.0)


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
        self._source: RMesh = builtin_mesh("plane")
        self._scene_mode = False
        self._mesh = make_mesh("plane")
        self.on_camera_changed: Callable[[], None] | None = None
        self._observed: Any = None
        self._observer_tag: int | None = None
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
        self._observe_camera()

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

    @property
    def source_mesh(self) -> RMesh:
        """The shown geometry as :class:`ttcore.render.Mesh` (atlas texture coordinates)."""
        return self._source

    @property
    def scene_mode(self) -> bool:
        return self._scene_mode

    def set_mesh(self, name: str, mesh: RMesh | None = None) -> None:
        """Show ``name`` (see :data:`MESHES`) in every viewport, keeping the textures.

        ``mesh`` gives the geometry of any other name (a loaded file, see :func:`load_mesh`).
        """
        if mesh is None:
            mesh = builtin_mesh(name)
        self._source = mesh
        self._mesh_name = name
        self._rebuild()
        self._reset_camera()
        self.render()

    def set_scene_mode(self, on: bool) -> None:
        """Scene mode: the textures are atlases rendered per texel (:mod:`ttcore.render`), shown
        unlit on the mesh's own texture coordinates; otherwise slices tiled and lit by VTK."""
        if bool(on) == self._scene_mode:
            return
        self._scene_mode = bool(on)
        self._rebuild()
        self.render()

    def camera_state(self) -> RCamera:
        """The (linked) camera as plain numbers, with its viewport's aspect ratio."""
        ren = self.plotter.renderers[0]
        if self._layout != "compare":
            ren = self.plotter.renderers[SLOTS.index(self._layout)]
        cam = ren.GetActiveCamera()
        w, h = ren.GetSize()
        return RCamera(position=tuple(cam.GetPosition()), focal_point=tuple(cam.GetFocalPoint()),
                       up=tuple(cam.GetViewUp()), view_angle=float(cam.GetViewAngle()),
                       aspect=float(w) / max(float(h), 1.0),
                       parallel=bool(cam.GetParallelProjection()),
                       parallel_scale=float(cam.GetParallelScale()),
                       clipping=None)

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
        self.on_camera_changed = None
        if self._observed is not None and self._observer_tag is not None:
            self._observed.RemoveObserver(self._observer_tag)
        self._observed = None
        self.plotter.close()

    # ---- internals -------------------------------------------------------------------
    def _rebuild(self) -> None:
        repeat = (1.0, 1.0) if self._scene_mode else self._source.repeat
        self._mesh = _polydata(self._source, repeat)
        for k, slot in enumerate(SLOTS):
            self.plotter.subplot(0, k)
            self.plotter.remove_actor(self._actors.pop(slot), render=False)
            self._add(slot)

    def _observe_camera(self) -> None:
        """Call :attr:`on_camera_changed` whenever the (linked) camera moves."""
        cam = self.plotter.renderers[0].GetActiveCamera()
        if cam is self._observed:
            return
        if self._observed is not None and self._observer_tag is not None:
            self._observed.RemoveObserver(self._observer_tag)
        self._observed = cam
        self._observer_tag = cam.AddObserver("ModifiedEvent", self._camera_modified)

    def _camera_modified(self, *_args: Any) -> None:
        if self.on_camera_changed is not None:
            self.on_camera_changed()

    def _add(self, slot: str) -> None:
        tex = self._textures[slot]
        scene = self._scene_mode
        self._actors[slot] = self.plotter.add_mesh(
            self._mesh, texture=tex, lighting=not scene and self._mesh_name != "plane",
            ambient=1.0 if scene else 0.6, diffuse=0.0 if scene else 0.45, specular=0.0,
            show_edges=False,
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
