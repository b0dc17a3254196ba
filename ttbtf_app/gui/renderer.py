"""The 3-D backend behind the views: an abstract renderer and its pyvista implementation.

After mne's 3-D backend: the view logic (:class:`~ttbtf_app.gui.scene.Scene`) talks to a
small :class:`Renderer` - a row of linked cells, each showing the one shared mesh with
its own texture and caption - and never to VTK. :class:`PyVistaRenderer` implements it
on any pyvista plotter: the window's ``pyvistaqt.QtInteractor`` or, in tests and
scripts, an off-screen ``pyvista.Plotter``. Only the GUI thread calls it.
"""

from __future__ import annotations

import abc
import logging
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np
import pyvista as pv

from ttcore.render import Camera as RCamera
from ttcore.render import Mesh as RMesh
from ttcore.render import builtin_mesh

__all__ = ["LOADED_REPEAT", "PyVistaRenderer", "Renderer", "load_mesh", "make_mesh"]

log = logging.getLogger(__name__)

#: Material tiles across a loaded mesh's UV atlas.
LOADED_REPEAT = (2.0, 2.0)

Rect = tuple[float, float, float, float]
#: A caption's distance from its cell's left and right edges, as a fraction of the cell.
_TEXT_MARGIN = 0.015
#: Pixels between a caption and the top and bottom of its band.
_BAND_PAD = 3
#: The caption band's largest share of a cell's height (a taller caption is cut).
_BAND_MAX = 0.5
#: At most this many of the mesh's points are projected to fit the camera to its outline.
_FIT_POINTS = 20000


class Renderer(abc.ABC):
    """A row of linked 3-D cells showing one mesh, each with its own texture and caption."""

    @property
    @abc.abstractmethod
    def cells(self) -> int:
        """How many cells there are."""

    @abc.abstractmethod
    def set_mesh(self, mesh: RMesh, repeat: tuple[float, float]) -> None:
        """Show ``mesh`` (texture coordinates times ``repeat``) in every cell."""

    @abc.abstractmethod
    def set_surface(self, cell: int, texture: np.ndarray | None, lit: bool) -> None:
        """``cell``'s look: a ``(H, W, 3)`` uint8 texture (None: plain grey) and shading."""

    @abc.abstractmethod
    def texture(self, cell: int) -> np.ndarray | None:
        """The texture ``cell`` holds, as the backend stores it."""

    @abc.abstractmethod
    def set_text(self, cell: int, text: str, size: int, colour: str = "#000000") -> None:
        """The caption at the top left of ``cell`` (``size`` in pixels); a line wider than
        the cell is broken between words, again whenever the cell's width changes. A cell
        showing the mesh keeps its caption in a band above the picture, never over it."""

    @abc.abstractmethod
    def set_overlay(self, cell: int, text: str | None, size: int) -> None:
        """A notice across ``cell`` with its picture dimmed (None: no notice)."""

    @abc.abstractmethod
    def overlay(self, cell: int) -> str | None:
        """The notice ``cell`` shows, if any."""

    @abc.abstractmethod
    def set_colour_bars(self, cell: int, bars: Sequence[tuple[str, float]], size: int) -> None:
        """Inferno colour bars from 0 to each ``vmax``, titled, stacked in ``cell``'s lower
        half (empty: none)."""

    @abc.abstractmethod
    def set_mesh_visible(self, cell: int, visible: bool) -> None:
        """Whether ``cell`` shows the mesh (a cell may hold text only)."""

    @abc.abstractmethod
    def set_viewports(self, rects: Sequence[Rect | None]) -> None:
        """Each cell's ``(x0, y0, x1, y1)`` in window fractions; None hides the cell."""

    @abc.abstractmethod
    def camera(self, cell: int) -> RCamera:
        """The (linked) camera as plain numbers, with ``cell``'s aspect ratio."""

    @abc.abstractmethod
    def set_camera(self, position: Sequence[float], focal_point: Sequence[float],
                   up: Sequence[float], fill: float) -> None:
        """Point the linked camera, then :meth:`fit` the mesh."""

    @abc.abstractmethod
    def fit(self, fill: float) -> None:
        """Move the camera along its view direction until the mesh's outline, as the
        camera sees it, spans ``fill`` of the pictures' width or height (whichever it
        reaches first), centred, keeping the viewing angle."""

    @abc.abstractmethod
    def on_camera_moved(self, callback: Callable[[], None] | None) -> None:
        """Call ``callback`` whenever the camera moves (None: stop)."""

    @abc.abstractmethod
    def render(self) -> None:
        """Draw now."""

    @abc.abstractmethod
    def image(self) -> np.ndarray:
        """The drawn window as ``(H, W, 3)`` uint8."""

    @abc.abstractmethod
    def save(self, path: str) -> None:
        """Write what is drawn as an image file."""

    @abc.abstractmethod
    def close(self) -> None:
        """Release the backend (idempotent)."""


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


@dataclass
class _Cell:
    """What one cell holds (VTK objects and the values they were made from)."""

    texture: pv.Texture | None = None
    caption: str = ""
    fitted_width: int = -1  # the cell width the caption's lines were broken for
    text_height: int = 0  # pixels the broken caption needs
    band: Any = None  # the renderer above the picture that holds the caption
    lit: bool = False
    visible: bool = True
    dimmed: bool = False
    actor: Any = None
    text: Any = None
    notice: Any = None
    notice_text: str | None = None
    bars: list[Any] = field(default_factory=list)


def _rect(values: Sequence[float]) -> Rect:
    """``(x0, y0, x1, y1)`` as floats."""
    x0, y0, x1, y1 = (float(v) for v in values)
    return x0, y0, x1, y1


def _rgb(colour: str) -> tuple[float, float, float]:
    from matplotlib.colors import to_rgb

    return tuple(float(c) for c in to_rgb(colour))  # type: ignore[return-value]


class PyVistaRenderer(Renderer):
    """:class:`Renderer` on a pyvista plotter with one subplot per cell (any ``shape``).

    Captions and notices are plain ``vtkTextActor`` objects at a fixed pixel size (the
    platform's font size, as the window passes it), not pyvista's corner annotations,
    which shrink long texts. A cell that shows the mesh is two renderers: its caption in a
    band across the top (one height for every such cell, the tallest caption's, so the
    linked camera sees the same picture in each) and the picture below it, whose
    viewport is what the camera's aspect and the scene mode's projection use. A cell
    without the mesh (text and colour bars) keeps its caption in its own renderer.

    Parameters
    ----------
    plotter
        A ``pyvista.Plotter`` (``off_screen=True`` in tests) or ``pyvistaqt.QtInteractor``.
    """

    def __init__(self, plotter: Any) -> None:
        self.plotter = plotter
        self._n = len(plotter.renderers)
        self._mesh = _polydata(builtin_mesh("plane"), (1.0, 1.0))
        self._cells = [_Cell() for _ in range(self._n)]
        self._callback: Callable[[], None] | None = None
        self._observed: Any = None
        self._tag: int | None = None
        self._window: Any = None
        self._start = 0
        self._closed = False
        self._rects: list[Rect | None] = [_rect(ren.GetViewport()) for ren in plotter.renderers]
        self._band = 0  # the caption band's height in pixels
        self._placed: tuple[Any, ...] = ()  # what the viewports were last computed from
        self._fill = 0.9
        plotter.set_background("white")
        for cell in range(self._n):
            self._add(cell)
            self._cells[cell].band = self._band_renderer()
        plotter.link_views()
        self._observe()

    @property
    def cells(self) -> int:
        return self._n

    @property
    def closed(self) -> bool:
        return self._closed

    def set_mesh(self, mesh: RMesh, repeat: tuple[float, float]) -> None:
        self._mesh = _polydata(mesh, repeat)
        for cell in range(self._n):
            self._add(cell)

    def set_surface(self, cell: int, texture: np.ndarray | None, lit: bool) -> None:
        c = self._cells[cell]
        tex = None
        if texture is not None:
            tex = pv.Texture(np.ascontiguousarray(texture))
            tex.repeat = True
            tex.interpolate = False
        relit = lit != c.lit
        c.texture, c.lit = tex, lit
        if relit:
            self._add(cell)
            return
        c.actor.texture = tex
        self._colour(cell)

    def texture(self, cell: int) -> np.ndarray | None:
        tex = self._cells[cell].texture
        return None if tex is None else tex.to_array()

    def lit(self, cell: int) -> bool:
        """Whether VTK shades ``cell`` (False: the texture is shown as it is)."""
        return bool(self._cells[cell].actor.prop.lighting)

    def set_text(self, cell: int, text: str, size: int, colour: str = "#000000") -> None:
        c = self._cells[cell]
        if c.text is None:
            c.text = self._text_actor(self._text_holder(cell), (0.0, 0.0), top=True)
            c.text.GetPositionCoordinate().SetCoordinateSystemToViewport()  # pixels
        prop = c.text.GetTextProperty()
        prop.SetFontSize(int(size))
        prop.SetColor(*_rgb(colour))
        c.caption = text
        self._fit_text(cell)
        self._place()

    def _fit_text(self, cell: int) -> None:
        """Break the caption's lines between words to fit the cell's width (a word wider
        than the cell stays whole)."""
        import vtk

        c = self._cells[cell]
        width = self._cell_width(cell)
        c.fitted_width = width
        room = width * (1.0 - 2 * _TEXT_MARGIN) - 2
        measure = vtk.vtkTextRenderer.GetInstance()
        prop, dpi = c.text.GetTextProperty(), int(self.plotter.render_window.GetDPI())

        def fits(line: str) -> bool:
            box = [0, 0, 0, 0]
            measure.GetBoundingBox(prop, line, box, dpi)
            return box[1] - box[0] <= room

        lines: list[str] = []
        for line in c.caption.split("\n"):
            words = line.split(" ")
            cur = words[0]
            for word in words[1:]:
                if fits(f"{cur} {word}"):
                    cur = f"{cur} {word}"
                else:
                    lines.append(cur)
                    cur = "  " + word  # a continued line is indented
            lines.append(cur)
        text = "\n".join(lines)
        c.text.SetInput(text)
        box = [0, 0, 0, 0]
        measure.GetBoundingBox(prop, text, box, dpi)
        c.text_height = 0 if not text.strip() else int(box[3] - box[2]) + 2 * _BAND_PAD

    def _cell_width(self, cell: int) -> int:
        """``cell``'s width in pixels (the whole window's while it is hidden)."""
        rect = self._rects[cell]
        width = int(self.plotter.render_window.GetSize()[0])
        return width if rect is None else int(round((rect[2] - rect[0]) * width))

    def _text_holder(self, cell: int) -> Any:
        """The renderer ``cell``'s caption is drawn in: the band above a mesh, else the cell."""
        c = self._cells[cell]
        return c.band if c.visible else self.plotter.renderers[cell]

    def _band_renderer(self) -> Any:
        """A renderer for one caption band: white, drawn only where its cell is, and never
        the target of a mouse drag (the drag turns the linked camera of the pictures)."""
        import vtk

        ren = vtk.vtkRenderer()
        ren.SetBackground(1.0, 1.0, 1.0)
        ren.SetInteractive(False)
        ren.SetViewport(0.0, 0.0, 0.001, 0.001)
        ren.SetDraw(False)
        self.plotter.render_window.AddRenderer(ren)
        return ren

    def caption_band(self) -> int:
        """The height in pixels of the band above every picture that holds its caption."""
        return self._band

    def _place(self, force: bool = False) -> None:
        """Each cell's renderers: its caption band (the tallest caption of the cells showing
        the mesh) above its picture. The band grows at once, and shrinks only when the cells
        change (a layout, a window size): a frame's caption one line shorter than the last
        does not make the pictures jump. When the band changes the mesh is fitted again."""
        width, height = (int(v) for v in self.plotter.render_window.GetSize())
        key = (width, height, tuple(self._rects), tuple(c.visible for c in self._cells))
        shown = [k for k, r in enumerate(self._rects) if r is not None and self._cells[k].visible]
        need = max([self._cells[k].text_height for k in shown] or [0])
        band = need if force or key != self._placed else max(need, self._band)
        if height > 0 and shown:
            cell_h = height * min(r[3] - r[1] for r in (self._rects[k] for k in shown) if r)
            band = min(band, int(_BAND_MAX * cell_h))
        changed = band != self._band
        self._band, self._placed = band, key
        frac = band / height if height > 0 else 0.0
        for k, (ren, rect) in enumerate(zip(self.plotter.renderers, self._rects, strict=True)):
            c = self._cells[k]
            if rect is None:
                for r in (ren, c.band):
                    r.SetViewport(0.0, 0.0, 0.001, 0.001)
                    r.SetDraw(False)
                continue
            x0, y0, x1, y1 = rect
            ren.SetDraw(True)
            if c.visible:
                ren.SetViewport(x0, y0, x1, y1 - frac)
                c.band.SetViewport(x0, y1 - frac, x1, y1)
                c.band.SetDraw(band > 0)
            else:
                ren.SetViewport(x0, y0, x1, y1)
                c.band.SetViewport(0.0, 0.0, 0.001, 0.001)
                c.band.SetDraw(False)
            if c.text is not None:
                top = band if c.visible else (y1 - y0) * height
                c.text.GetPositionCoordinate().SetValue(
                    _TEXT_MARGIN * (x1 - x0) * width, top - _BAND_PAD)
        if changed and not force:
            self.fit(self._fill)

    def text_box(self, cell: int) -> tuple[int, int, int, int]:
        """The caption's pixel box ``(x0, x1, y0, y1)`` in the window, for tests."""
        actor, ren = self._cells[cell].text, self._text_holder(cell)
        box = [0.0] * 4
        actor.GetBoundingBox(ren, box)  # relative to the anchor
        x, y = actor.GetPositionCoordinate().GetComputedDisplayValue(ren)
        return (int(box[0] + x), int(box[1] + x), int(box[2] + y), int(box[3] + y))

    def text(self, cell: int) -> str:
        """The caption of ``cell`` (for tests)."""
        t = self._cells[cell].text
        return "" if t is None else str(t.GetInput())

    def text_colour(self, cell: int) -> tuple[float, float, float]:
        """The caption colour of ``cell`` as RGB in [0, 1] (for tests)."""
        r, g, b = self._cells[cell].text.GetTextProperty().GetColor()
        return float(r), float(g), float(b)

    def text_size(self, cell: int) -> int:
        """The caption's font size in pixels (for tests)."""
        return int(self._cells[cell].text.GetTextProperty().GetFontSize())

    def set_overlay(self, cell: int, text: str | None, size: int) -> None:
        c = self._cells[cell]
        if c.notice is None:
            c.notice = self._text_actor(self.plotter.renderers[cell], (0.5, 0.5), top=False,
                                        centre=True)
            prop = c.notice.GetTextProperty()
            prop.SetColor(1.0, 1.0, 1.0)
            prop.SetBackgroundColor(0.15, 0.15, 0.15)
            prop.SetBackgroundOpacity(0.8)
            prop.BoldOn()
        c.notice_text = text
        c.notice.SetInput(text or "")
        c.notice.GetTextProperty().SetFontSize(int(size))
        c.notice.SetVisibility(text is not None)
        c.dimmed = text is not None
        self._colour(cell)

    def overlay(self, cell: int) -> str | None:
        return self._cells[cell].notice_text

    def set_colour_bars(self, cell: int, bars: Sequence[tuple[str, float]], size: int) -> None:
        c = self._cells[cell]
        ren = self.plotter.renderers[cell]
        for bar in c.bars:
            ren.RemoveViewProp(bar)
        c.bars = []
        n = len(bars)
        for k, (title, vmax) in enumerate(bars):
            bar = self._colour_bar(title, vmax, size)
            height = min(0.25, 0.55 / max(n, 1))
            bar.GetPositionCoordinate().SetValue(0.06, 0.03 + (n - 1 - k) * height)
            bar.SetWidth(0.88)
            bar.SetHeight(height)
            ren.AddViewProp(bar)
            c.bars.append(bar)

    @staticmethod
    def _colour_bar(title: str, vmax: float, size: int) -> Any:
        import vtk

        lut = pv.LookupTable(cmap="inferno", n_values=256)
        lut.scalar_range = (0.0, float(vmax))
        bar = vtk.vtkScalarBarActor()
        bar.SetLookupTable(lut)
        bar.SetOrientationToHorizontal()
        bar.SetTitle(title)
        bar.SetNumberOfLabels(5)
        bar.SetLabelFormat("%.3g")
        bar.UnconstrainedFontSizeOn()
        bar.SetBarRatio(0.35)
        bar.SetTextPositionToPrecedeScalarBar()
        bar.GetPositionCoordinate().SetCoordinateSystemToNormalizedViewport()
        for prop in (bar.GetTitleTextProperty(), bar.GetLabelTextProperty()):
            prop.SetColor(0.0, 0.0, 0.0)
            prop.SetFontSize(int(size))
            prop.SetFontFamilyToArial()
            prop.ItalicOff()
            prop.BoldOff()
            prop.ShadowOff()
        return bar

    def colour_bars(self, cell: int) -> list[tuple[str, tuple[float, float]]]:
        """(title, range) of ``cell``'s colour bars (for tests)."""
        return [(str(b.GetTitle()), tuple(b.GetLookupTable().GetRange()))
                for b in self._cells[cell].bars]

    def set_mesh_visible(self, cell: int, visible: bool) -> None:
        c = self._cells[cell]
        if c.text is not None:
            self._text_holder(cell).RemoveViewProp(c.text)
        c.visible = bool(visible)
        c.actor.SetVisibility(bool(visible))
        if c.text is not None:
            self._text_holder(cell).AddViewProp(c.text)
        self._place()

    def set_viewports(self, rects: Sequence[Rect | None]) -> None:
        if len(rects) != self._n:
            raise ValueError(f"{len(rects)} viewports for {self._n} cells")
        self._rects = [None if r is None else _rect(r) for r in rects]
        for cell in range(self._n):
            if self._cells[cell].text is not None:
                self._fit_text(cell)  # the cell's width may have changed
        self._place(force=True)

    def camera(self, cell: int) -> RCamera:
        ren = self.plotter.renderers[cell]
        cam = ren.GetActiveCamera()
        w, h = ren.GetSize()
        return RCamera(position=tuple(cam.GetPosition()), focal_point=tuple(cam.GetFocalPoint()),
                       up=tuple(cam.GetViewUp()), view_angle=float(cam.GetViewAngle()),
                       aspect=float(w) / max(float(h), 1.0),
                       parallel=bool(cam.GetParallelProjection()),
                       parallel_scale=float(cam.GetParallelScale()),
                       clipping=None)

    def set_camera(self, position: Sequence[float], focal_point: Sequence[float],
                   up: Sequence[float], fill: float) -> None:
        cam = self.plotter.renderers[0].camera
        cam.position, cam.focal_point, cam.up = tuple(position), tuple(focal_point), tuple(up)
        self.fit(fill)

    def fit(self, fill: float) -> None:
        """VTK's reset (the mesh's bounding sphere in view, centred), then the distance
        corrected on the projected points - a bounding sphere is much larger than a flat
        or draped outline - a few times, as a perspective view is not linear in it."""
        self._fill = float(fill)
        self._place()
        shown = [k for k, r in enumerate(self._rects) if r is not None and self._cells[k].visible]
        k = shown[0] if shown else 0
        ren = self.plotter.renderers[k]  # a picture the camera is seen in (all alike)
        ren.reset_camera()
        points = np.asarray(self._mesh.points, dtype=np.float64)
        points = points[::max(1, len(points) // _FIT_POINTS)]
        cam = ren.GetActiveCamera()
        if min(ren.GetSize()) < 2:
            return  # not laid out yet (a window before it is shown): fitted on its first resize
        for _ in range(6):
            sx, sy, depth = self.camera(k).project(points)
            if not cam.GetParallelProjection() and (depth <= 0).any():
                break  # the camera is inside the mesh: VTK's reset is as good as it gets
            reach = float(max(np.abs(sx).max(), np.abs(sy).max()))
            if not np.isfinite(reach) or reach <= 0 or abs(reach / fill - 1.0) < 0.01:
                break
            if cam.GetParallelProjection():
                cam.SetParallelScale(cam.GetParallelScale() * reach / fill)
            else:
                cam.Dolly(fill / reach)
        ren.reset_camera_clipping_range()

    def on_camera_moved(self, callback: Callable[[], None] | None) -> None:
        self._callback = callback

    def render(self) -> None:
        if not self._closed:
            self._refit()
            self.plotter.render()

    def _refit(self, *_args: Any) -> None:
        """Break the captions anew where a cell's width changed (layout, window size); runs
        before every render (also those the Qt widget starts itself, as on a resize)."""
        for cell, c in enumerate(self._cells):
            if c.text is not None and self._cell_width(cell) != c.fitted_width:
                self._fit_text(cell)
        self._place()

    def image(self) -> np.ndarray:
        self.render()
        return np.asarray(self.plotter.screenshot(None, return_img=True))

    def save(self, path: str) -> None:
        self.render()
        self.plotter.screenshot(path)

    def close(self) -> None:
        if self._closed:
            return
        self._closed = True
        self._callback = None
        if self._observed is not None and self._tag is not None:
            self._observed.RemoveObserver(self._tag)
            self._window.RemoveObserver(self._start)
        self._observed = None
        for c in self._cells:
            self.plotter.render_window.RemoveRenderer(c.band)
        self.plotter.close()

    # ---- internals -------------------------------------------------------------------
    def _add(self, cell: int) -> None:
        c = self._cells[cell]
        self._subplot(cell)
        if c.actor is not None:
            self.plotter.remove_actor(c.actor, render=False)
        c.actor = self.plotter.add_mesh(
            # unlit: the texture's colours exactly; lit: VTK's lights shade a slice on a shape
            self._mesh, texture=c.texture, lighting=c.lit, ambient=0.6 if c.lit else 1.0,
            diffuse=0.45 if c.lit else 0.0, specular=0.0, show_edges=False,
            name=f"mesh-{cell}", render=False)
        c.actor.SetVisibility(c.visible)
        self._colour(cell)

    def _colour(self, cell: int) -> None:
        """White under a texture (grey without), dimmed behind a notice."""
        c = self._cells[cell]
        base = 1.0 if c.texture is not None else 0.8
        c.actor.prop.color = (base, base, base)
        c.actor.prop.opacity = 0.35 if c.dimmed else 1.0

    @staticmethod
    def _text_actor(ren: Any, at: tuple[float, float], top: bool, centre: bool = False) -> Any:
        import vtk

        actor = vtk.vtkTextActor()
        actor.GetPositionCoordinate().SetCoordinateSystemToNormalizedViewport()
        actor.GetPositionCoordinate().SetValue(*at)
        prop = actor.GetTextProperty()
        prop.SetFontFamilyToArial()
        prop.SetFrame(False)
        prop.ShadowOff()
        if top:
            prop.SetVerticalJustificationToTop()
        if centre:
            prop.SetJustificationToCentered()
            prop.SetVerticalJustificationToCentered()
        ren.AddViewProp(actor)
        return actor

    def _subplot(self, cell: int) -> None:
        loc = np.atleast_1d(self.plotter.renderers.index_to_loc(cell))
        self.plotter.subplot(*(int(i) for i in loc))

    def _observe(self) -> None:
        """Hear of every move of the (linked) camera."""
        cam = self.plotter.renderers[0].GetActiveCamera()
        self._observed = cam
        self._tag = cam.AddObserver("ModifiedEvent", self._modified)
        self._window = self.plotter.render_window  # any cell may be drawn alone: the window's
        self._start = self._window.AddObserver("StartEvent", self._refit)

    def _modified(self, *_args: Any) -> None:
        if self._callback is not None:
            self._callback()
