"""The 3-D viewports' logic: which slot shows what, the grid, meshes, captions, overlays.

:class:`Scene` drives a :class:`~ttbtf_app.gui.renderer.Renderer` (one cell per slot),
so the same code runs in the window (on a ``pyvistaqt.QtInteractor``) and in tests or
scripts (on an off-screen ``pyvista.Plotter``). The GUI thread calls it only with ready
arrays: workers decode slices (:mod:`ttbtf_app.frames`), the scene just uploads them as
textures.

The side-by-side grid has two rows and one column per shown method beside the
original's: the pictures on top (the original, then each method's result), below them
each method's error map, and under the original an *info* cell that says what the
pictures are (directions, light, the error scale). In scene mode
(:meth:`Scene.set_scene_mode`) the textures are atlases rendered per texel with
:mod:`ttcore.render` on the mesh's own texture coordinates (with ``v`` reversed, see
:func:`ttbtf_app.frames.flip_v`), unlit by VTK (the BTF holds the shading).
"""

from __future__ import annotations

import logging
from collections.abc import Callable, Sequence
from typing import Literal

import numpy as np

from ttcore.render import MESHES, builtin_mesh
from ttcore.render import Camera as RCamera
from ttcore.render import Mesh as RMesh

from .. import session as ses
from ..frames import ORIGINAL, error_slot, flip_v, method_of
from .renderer import Rect, Renderer

__all__ = ["INFO", "MESHES", "ORIGINAL", "STALE_TEXT", "Scene", "default_slots",
           "default_titles", "error_slot"]

log = logging.getLogger(__name__)

#: The cell under the original that says what the pictures show.
INFO = "info"
CAPTION_COLOUR = "#000000"
#: The notice over a picture while a newer one is computed.
STALE_TEXT = "updating..."
MeshName = Literal["plane", "sphere", "cylinder", "cloth"]

#: Default camera (position, focal point, up) per built-in mesh; others use the sphere's.
#: The plane is seen from straight above, so a slice fills its viewport (x right, y down).
_CAMERAS = {
    "plane": ((0, 0, 2.2), (0, 0, 0), (0, 1, 0)),
    "cloth": ((1.0, -1.3, 1.1), (0, 0, -0.25), (0, 0, 1)),
    "sphere": ((0, -2.2, 0.9), (0, 0, 0), (0, 0, 1)),
}
#: How much of a picture's width or height the mesh's outline spans after a fit.
FILL = 0.92


def default_slots() -> tuple[str, ...]:
    """Every slot: the original, one per registered method, the info cell, one error map
    per method."""
    names = [m.name for m in ses.listed_methods()]
    return (ORIGINAL, *names, INFO, *(error_slot(n) for n in names))


def default_titles() -> dict[str, str]:
    """Each slot's title: the methods' labels from the registry."""
    out = {ORIGINAL: "Original", INFO: ""}
    for m in ses.listed_methods():
        out[m.name] = m.label
        out[error_slot(m.name)] = f"{m.label}: error"
    return out


class Scene:
    """Textured meshes in linked viewports, one per slot, in a two-row grid.

    Parameters
    ----------
    renderer
        A backend with one cell per slot.
    slots, titles
        The slots (default :func:`default_slots`) and each viewport's title.
    font_size
        Caption size in pixels (the window passes the platform's).

    Attributes
    ----------
    shown_methods, mesh_name, source_mesh, scene_mode, layout, stale
        What is shown: read them, change them through the ``set_*`` methods (``stale``: the
        pictures are being replaced, each shows :data:`STALE_TEXT`; ``source_mesh``: the
        geometry with its atlas texture coordinates).
    """

    def __init__(self, renderer: Renderer, slots: Sequence[str] | None = None,
                 titles: dict[str, str] | None = None, font_size: int = 12) -> None:
        slots = default_slots() if slots is None else tuple(slots)
        if renderer.cells != len(slots):
            raise ValueError(f"the renderer has {renderer.cells} cells for {len(slots)} slots")
        self.renderer = renderer
        self.slots = tuple(slots)
        self.methods = tuple(s for s in self.slots if s not in (ORIGINAL, INFO)
                             and method_of(s) is None)
        self.titles = default_titles() if titles is None else dict(titles)
        self.colours = {s: ses.method_colour(method_of(s) or s) if (method_of(s) or s) in
                        self.methods else CAPTION_COLOUR for s in self.slots}
        self._default_colours = dict(self.colours)
        self.font_size = font_size
        self.shown_methods: tuple[str, ...] = self.methods
        self.mesh_name = "plane"
        self.source_mesh: RMesh = builtin_mesh("plane")
        self.scene_mode = False
        self.stale = False
        self.layout = "compare"
        self._textures: dict[str, np.ndarray | None] = dict.fromkeys(self.slots)
        self._captions: dict[str, str] = dict.fromkeys(self.slots, "")
        self._rects: dict[str, Rect | None] = dict.fromkeys(self.slots)
        self._on_camera: Callable[[], None] | None = None
        self.renderer.set_mesh_visible(self.slots.index(INFO), False)
        self._rebuild()
        self._reset_camera()
        self.set_layout("compare")

    # ---- state -----------------------------------------------------------------------
    @property
    def shown(self) -> tuple[str, ...]:
        """The slots the grid shows: top row, then bottom row."""
        top = (ORIGINAL, *self.shown_methods)
        return (*top, INFO, *(error_slot(m) for m in self.shown_methods))

    @property
    def repeat(self) -> tuple[float, float]:
        """Texture tiles across the mesh: the mesh's own in slice mode, one atlas in scene mode."""
        if self.scene_mode:
            return 1.0, 1.0
        u, v = self.source_mesh.repeat
        return float(u), float(v)

    def shown_mesh(self) -> RMesh:
        """The geometry as displayed (in scene mode with ``v`` reversed, see ``flip_v``)."""
        return flip_v(self.source_mesh) if self.scene_mode else self.source_mesh

    def texture_coordinates(self) -> np.ndarray:
        """The shown mesh's texture coordinates, ``(P, 2)``."""
        return np.asarray(self.shown_mesh().uv) * np.asarray(self.repeat)

    @property
    def on_camera_changed(self) -> Callable[[], None] | None:
        return self._on_camera

    @on_camera_changed.setter
    def on_camera_changed(self, callback: Callable[[], None] | None) -> None:
        self._on_camera = callback
        self.renderer.on_camera_moved(callback)

    # ---- changes ---------------------------------------------------------------------
    def set_methods(self, names: Sequence[str]) -> None:
        """Show the original and these methods' results and error maps."""
        unknown = [n for n in names if n not in self.methods]
        if unknown:
            raise ValueError(f"unknown methods {unknown}")
        self.shown_methods = tuple(m for m in self.methods if m in names)
        if self.layout not in ("compare", *self.shown):
            self.layout = "compare"
        self.set_layout(self.layout)

    def set_mesh(self, name: str, mesh: RMesh | None = None) -> None:
        """Show ``name`` (see :data:`MESHES`) in every viewport, keeping the textures.

        ``mesh`` gives the geometry of any other name (a loaded file, see
        :func:`~ttbtf_app.gui.renderer.load_mesh`).
        """
        self.source_mesh = builtin_mesh(name) if mesh is None else mesh
        self.mesh_name = name
        self._rebuild()
        self._reset_camera()
        self.render()

    def set_scene_mode(self, on: bool) -> None:
        """Scene mode: the textures are atlases rendered per texel (:mod:`ttcore.render`), shown
        unlit on the mesh's own texture coordinates; otherwise slices tiled and lit by VTK."""
        if bool(on) == self.scene_mode:
            return
        self.scene_mode = bool(on)
        self._rebuild()
        self.render()

    def camera_state(self) -> RCamera:
        """The (linked) camera as plain numbers, with the aspect of a picture's viewport."""
        return self.renderer.camera(self.slots.index(
            ORIGINAL if self.layout == "compare" else self.layout))

    def set_layout(self, layout: str) -> None:
        """``"compare"``: the grid; a slot name: that viewport alone."""
        if layout != "compare" and (layout not in self.slots or layout == INFO):
            raise ValueError(f"unknown layout {layout!r}")
        self.layout = layout
        self._rects = dict.fromkeys(self.slots)
        if layout == "compare":
            cols = 1 + len(self.shown_methods)
            for row, names in enumerate((self.shown[:cols], self.shown[cols:])):
                for k, slot in enumerate(names):
                    self._rects[slot] = (k / cols, 0.5 - 0.5 * row, (k + 1) / cols,
                                         1.0 - 0.5 * row)
        else:
            self._rects[layout] = (0.0, 0.0, 1.0, 1.0)
        self.renderer.set_viewports([self._rects[s] for s in self.slots])
        self.fit_camera()
        self.render()

    def set_texture(self, slot: str, rgb: np.ndarray | None, caption: str = "") -> None:
        """Upload a (Y, X, 3) uint8 image as ``slot``'s texture (None: blank grey mesh), and
        the lines its caption shows below the title."""
        if slot not in self.slots:
            raise ValueError(f"unknown slot {slot!r}")
        if rgb is not None:
            a = np.ascontiguousarray(rgb)
            if a.ndim != 3 or a.shape[2] not in (3, 4) or a.dtype != np.uint8:
                raise ValueError(f"a texture must be (Y, X, 3) uint8, got {a.shape} {a.dtype}")
            rgb = a
        self._textures[slot] = rgb
        self._captions[slot] = caption
        self.renderer.set_surface(self.slots.index(slot), rgb, self._lit())
        self._set_caption(slot)

    def set_caption(self, slot: str, caption: str) -> None:
        """The lines below ``slot``'s title."""
        self._captions[slot] = caption
        self._set_caption(slot)

    def set_colour(self, slot: str, colour: str | None) -> None:
        """``slot``'s caption colour: the shown result's own (its swatch in the table), or
        None for the method's."""
        self.colours[slot] = colour or self._default_colours[slot]
        self._set_caption(slot)

    def caption(self, slot: str) -> str:
        """The text ``slot``'s viewport shows."""
        lines = [self.titles.get(slot, slot)] if self.titles.get(slot, slot) else []
        if self._captions[slot]:
            lines.append(self._captions[slot])
        elif self._textures[slot] is None and slot not in (ORIGINAL, INFO):
            lines.append("(no result yet)")
        return "\n".join(lines)

    def set_colour_bars(self, bars: Sequence[tuple[str, float]]) -> None:
        """The error maps' colour bars in the info cell: ``(title, vmax)`` each."""
        self.renderer.set_colour_bars(self.slots.index(INFO), bars, self.font_size)

    def set_stale(self, stale: bool) -> None:
        """Mark every picture as being replaced (a notice over it, dimmed), or not."""
        self.stale = bool(stale)
        for k, slot in enumerate(self.slots):
            if slot != INFO:
                self.renderer.set_overlay(k, STALE_TEXT if stale else None, self.font_size)

    def overlay(self, slot: str) -> str | None:
        return self.renderer.overlay(self.slots.index(slot))

    def set_font_size(self, size: int) -> None:
        self.font_size = int(size)
        for slot in self.slots:
            self._set_caption(slot)

    def texture_image(self, slot: str) -> np.ndarray | None:
        """The image last uploaded to ``slot`` (as the backend holds it), for tests."""
        return self.renderer.texture(self.slots.index(slot))

    # ---- drawing ---------------------------------------------------------------------
    def render(self) -> None:
        self.renderer.render()

    def image(self) -> np.ndarray:
        """The rendered frame as (H, W, 3) uint8."""
        return self.renderer.image()

    def slot_image(self, slot: str) -> np.ndarray:
        """The rendered pixels of one viewport (empty when it is not shown)."""
        img = self.image()
        rect = self._rects.get(slot)
        if rect is None:
            return img[:0]
        h, w = img.shape[:2]
        x0, y0, x1, y1 = rect
        return img[int(round(h * (1 - y1))):int(round(h * (1 - y0))),
                   int(round(w * x0)):int(round(w * x1))]

    def save_screenshot(self, path: str) -> None:
        self.renderer.save(path)

    def fit_camera(self) -> None:
        """Fit the mesh's outline into its pictures (:data:`FILL` of their width or height)."""
        self.renderer.fit(FILL)

    def close(self) -> None:
        self.renderer.close()

    # ---- internals -------------------------------------------------------------------
    def _lit(self) -> bool:
        return not self.scene_mode and self.mesh_name != "plane"

    def _rebuild(self) -> None:
        self.renderer.set_mesh(self.shown_mesh(), self.repeat)
        for k, slot in enumerate(self.slots):
            self.renderer.set_surface(k, self._textures[slot], self._lit())
            self._set_caption(slot)

    def _set_caption(self, slot: str) -> None:
        self.renderer.set_text(self.slots.index(slot), self.caption(slot), self.font_size,
                               self.colours[slot])

    def _reset_camera(self) -> None:
        position, focal, up = _CAMERAS.get(self.mesh_name, _CAMERAS["sphere"])
        self.renderer.set_camera(position, focal, up, FILL)
