"""The 3-D view of the window: linked viewports and the controls above them.

:class:`ViewportsView` hosts a ``pyvistaqt.QtInteractor`` behind a
:class:`~ttbtf_app.gui.scene.Scene` (all the view logic), the mesh / layout / camera
bar and the scene-mode bar (mode, atlas size, light). It computes nothing: it says
when a new frame is wanted and uploads what it is given.
"""

from __future__ import annotations

import logging
import weakref
from pathlib import Path
from typing import Any

from qtpy.QtCore import QEvent, QObject, Qt, QTimer, Signal
from qtpy.QtGui import QFontInfo
from qtpy.QtWidgets import (
    QApplication,
    QCheckBox,
    QComboBox,
    QHBoxLayout,
    QLabel,
    QPushButton,
    QSlider,
    QVBoxLayout,
    QWidget,
)
from superqt import QFlowLayout

from ..frames import DEFAULT_FILL, SceneOptions
from . import dialogs
from .renderer import PyVistaRenderer, load_mesh
from .scene import INFO, MESHES, Scene, default_slots
from .settings import Settings

__all__ = ["ViewportsView", "live_interactors"]

log = logging.getLogger(__name__)

_INTERACTORS: weakref.WeakSet[Any] = weakref.WeakSet()
MESH_FILTER = "Meshes (*.obj *.ply *.vtk *.vtp *.stl *.glb *.gltf);;All files (*)"


def live_interactors() -> list[Any]:
    """QtInteractors the app created and has not closed yet (for leak checks)."""
    return [p for p in list(_INTERACTORS) if not getattr(p, "_closed", True)]


def platform_pixels() -> int:
    """The platform's font size in pixels (the captions' size)."""
    app = QApplication.instance()
    if not isinstance(app, QApplication):
        return 12
    return max(8, QFontInfo(app.font()).pixelSize())


def _group(*widgets: QWidget) -> QWidget:
    """Widgets that stay together on one row of the wrapping bar."""
    host = QWidget()
    row = QHBoxLayout(host)
    row.setContentsMargins(0, 0, 6, 0)
    for w in widgets:
        row.addWidget(w)
    return host


def _make_interactor(parent: QWidget, cells: int) -> Any:
    from pyvistaqt import QtInteractor

    plotter = QtInteractor(parent, shape=(1, cells), border=False, auto_update=False)
    _INTERACTORS.add(plotter)
    return plotter


class ViewportsView(QWidget):
    """Linked 3-D viewports (original, results, error map) with their controls.

    Signals
    -------
    frame_wanted()
        Something a frame depends on changed (scene mode, its options).
    scene_frame_wanted()
        The camera or the light moved in scene mode (gathered over a few ms).
    scene_mode_changed(bool)
        Scene mode switched on or off.
    layouts_changed()
        The layouts on offer changed (the shown methods changed).
    scale_changed(bool)
        The error maps' colour scale: shared (True) or one per view.
    mesh_changed()
        Another mesh is shown.
    failed(str, str)
        (title, message) of something the user asked for that did not work.
    status(str, int)
        A status-bar message and how long to show it (ms).
    """

    frame_wanted = Signal()
    scene_frame_wanted = Signal()
    scene_mode_changed = Signal(bool)
    layouts_changed = Signal()
    scale_changed = Signal(bool)
    mesh_changed = Signal()
    failed = Signal(str, str)
    status = Signal(str, int)

    def __init__(self, settings: Settings, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.settings = settings
        self._closed = False
        self._meshes: dict[str, Any] = {}  # loaded mesh files by combo key
        vl = QVBoxLayout(self)
        vl.setContentsMargins(0, 0, 0, 0)
        slots = default_slots()
        self.plotter = _make_interactor(self, len(slots))
        self.plotter.setToolTip("3-D view: drag to orbit, wheel to zoom; the cameras are linked")
        self.scene = Scene(PyVistaRenderer(self.plotter), slots, font_size=platform_pixels())
        bars = QWidget()
        self._flow = QFlowLayout(bars)  # wraps onto more rows in a narrow window
        self._flow.setContentsMargins(2, 2, 2, 2)
        for group in (*self._build_view_bar(), *self._build_scene_bar()):
            self._flow.addWidget(group)
        vl.addWidget(bars)
        vl.addWidget(self.plotter, 1)
        self.plotter.installEventFilter(self)
        self._timer = QTimer(self)
        self._timer.setSingleShot(True)
        self._timer.setInterval(10)  # gathers the camera's many Modified events
        self._timer.timeout.connect(self.scene_frame_wanted)
        self.scene.on_camera_changed = self._camera_moved
        self._light_moved(request=False)

    def _build_view_bar(self) -> list[QWidget]:
        self.mesh_combo = QComboBox()
        for m in MESHES:
            self.mesh_combo.addItem(m.capitalize(), m)
        self.mesh_combo.setToolTip("Mesh the decoded slice is shown on")
        self.layout_combo = QComboBox()
        self.layout_combo.setToolTip("The linked viewports side by side (the original, one per "
                                     "chosen method, the error map) or one of them alone "
                                     "(Ctrl+1, Ctrl+2, ...)")
        self._fill_layouts()
        self.reset_camera = QPushButton("Reset camera")
        self.reset_camera.setToolTip("Put the camera back to the default view of the mesh")
        self.load_mesh_button = QPushButton("Load mesh...")
        self.load_mesh_button.setToolTip("Show a mesh file with texture coordinates (OBJ, PLY, "
                                         "VTK, ...); the scene mode renders the BTF on it")
        self.shared_scale = QCheckBox("One error scale")
        self.shared_scale.setChecked(True)
        self.shared_scale.setToolTip("Colour every method's error map on one scale (0 to the "
                                     "largest error of all), so they compare by eye; off: "
                                     "each map on its own scale")
        self.shared_scale.toggled.connect(self.scale_changed)
        self.mesh_combo.currentIndexChanged.connect(lambda _i: self._mesh_changed())
        self.layout_combo.currentIndexChanged.connect(self._layout_chosen)
        self.reset_camera.clicked.connect(self._mesh_changed)
        self.load_mesh_button.clicked.connect(lambda: self.load_mesh())
        return [_group(QLabel("Mesh:"), self.mesh_combo, self.load_mesh_button),
                _group(QLabel("Layout:"), self.layout_combo, self.reset_camera),
                _group(self.shared_scale)]

    def _build_scene_bar(self) -> list[QWidget]:
        self.scene_check = QCheckBox("Scene mode")
        self.scene_check.setToolTip(
            "Render the BTF on the mesh: every visible texel decoded at its own view and light "
            "direction (orbit the camera, move the light); off: one (view, light) slice")
        self.scene_mode_combo = QComboBox()
        self.scene_mode_combo.addItem("Nearest directions", "nearest")
        self.scene_mode_combo.addItem("Interpolated (3 x 3)", "interpolated")
        self.scene_mode_combo.setToolTip("Map each texel's view and light to the nearest sampled "
                                         "directions, or blend the 3 nearest of each")
        self.texture_combo = QComboBox()
        for n in (128, 256, 512):
            self.texture_combo.addItem(f"{n} texels", n)
        self.texture_combo.setCurrentIndex(1)
        self.texture_combo.setToolTip("Resolution of the texture rendered on the mesh (columns)")
        self.light_az = QSlider(Qt.Orientation.Horizontal)
        self.light_az.setRange(0, 359)
        self.light_az.setValue(225)
        self.light_az.setToolTip("Light azimuth in degrees (world, from +x towards +y); "
                                 "Alt+Left / Alt+Right")
        self.light_el = QSlider(Qt.Orientation.Horizontal)
        self.light_el.setRange(-10, 90)
        self.light_el.setValue(45)
        self.light_el.setToolTip("Light elevation in degrees above the ground plane; "
                                 "Alt+Up / Alt+Down")
        self.light_label = QLabel()
        self.light_label.setToolTip("The distant light's azimuth and elevation")
        self.fill = QSlider(Qt.Orientation.Horizontal)
        self.fill.setRange(0, 100)
        self.fill.setValue(round(100 * DEFAULT_FILL))
        self.fill.setToolTip("Fill light: adds the BTF as lit from the camera, at this "
                             "percentage, so sides the light misses show the material dimly "
                             "instead of black (0: key light only)")
        for w in (self.light_az, self.light_el, self.fill):
            w.setMinimumWidth(70)
            w.setMaximumWidth(140)
        self.scene_check.toggled.connect(self.set_scene_mode)
        self.scene_mode_combo.currentIndexChanged.connect(lambda _i: self.frame_wanted.emit())
        self.texture_combo.currentIndexChanged.connect(lambda _i: self.frame_wanted.emit())
        self.light_az.valueChanged.connect(lambda _v: self._light_moved())
        self.light_el.valueChanged.connect(lambda _v: self._light_moved())
        self.fill.valueChanged.connect(lambda _v: self._light_moved())
        return [_group(self.scene_check, self.scene_mode_combo, self.texture_combo),
                _group(QLabel("Light:"), self.light_az, self.light_el, self.light_label),
                _group(QLabel("Fill:"), self.fill)]

    # ---- which viewports ----------------------------------------------------------------
    def set_methods(self, names: list[str]) -> None:
        """Show the original and these methods' pictures and error maps."""
        chosen = tuple(n for n in names if n in self.scene.methods)
        if chosen == self.scene.shown_methods:
            return
        self.scene.set_methods(chosen)
        self._fill_layouts()
        self.layouts_changed.emit()

    def _fill_layouts(self) -> None:
        combo = self.layout_combo
        combo.blockSignals(True)
        combo.clear()
        combo.addItem("Side by side (linked)", "compare")
        for s in self.scene.shown:
            if s != INFO:
                combo.addItem(self.scene.titles.get(s, s), s)
        combo.setCurrentIndex(max(0, combo.findData(self.scene.layout)))
        combo.blockSignals(False)

    def _layout_chosen(self, _index: int) -> None:
        if self.layout_combo.currentData() is not None:
            self.scene.set_layout(self.layout_combo.currentData())

    # ---- scene mode and light ----------------------------------------------------------
    def set_scene_mode(self, on: bool) -> None:
        """Render the BTF per texel on the mesh (True) or show one slice (False)."""
        if self.scene_check.isChecked() != bool(on):
            self.scene_check.setChecked(bool(on))  # comes back here through toggled
            return
        self.scene.set_scene_mode(bool(on))
        for w in (self.scene_mode_combo, self.texture_combo, self.light_az, self.light_el,
                  self.fill):
            w.setEnabled(bool(on))
        self.scene_mode_changed.emit(bool(on))

    def scene_options(self) -> SceneOptions:
        return SceneOptions(mode=self.scene_mode_combo.currentData(),
                            texture=int(self.texture_combo.currentData()),
                            fill=self.fill.value() / 100.0)

    def set_light(self, azimuth: float, elevation: float) -> None:
        """Move the scene's distant light (degrees; elevation clamped to -10..90)."""
        self.light_az.setValue(int(round(azimuth)) % 360)
        self.light_el.setValue(int(round(min(max(elevation, -10), 90))))

    def light(self) -> tuple[float, float]:
        return float(self.light_az.value()), float(self.light_el.value())

    def move_light(self, d_azimuth: float, d_elevation: float) -> None:
        az, el = self.light()
        self.set_light(az + d_azimuth, el + d_elevation)

    def _light_moved(self, request: bool = True) -> None:
        az, el = self.light()
        self.light_label.setText(f"az {az:.0f}\u00b0, el {el:.0f}\u00b0")
        if request:
            self._camera_moved()

    def _camera_moved(self) -> None:
        if not self._closed and self.scene.scene_mode:
            self._timer.start()

    def frame_pending(self) -> bool:
        """A camera or light move is gathered and about to ask for a scene frame."""
        return self._timer.isActive()

    # ---- meshes --------------------------------------------------------------------------
    def mesh_key(self) -> str:
        return str(self.mesh_combo.currentData())

    def _mesh_changed(self) -> None:
        key = self.mesh_key()
        self.scene.set_mesh(key, self._meshes.get(key))
        self.mesh_changed.emit()

    def load_mesh(self, path: str | None = None) -> bool:
        """Add a mesh file (with texture coordinates) to the mesh list and show it."""
        path = path or dialogs.get_open_path(self, self.settings.last_folder(), "Load mesh",
                                             MESH_FILTER)
        if not path:
            return False
        try:
            mesh = load_mesh(path)
        except ValueError as exc:
            self.failed.emit("Cannot load the mesh", str(exc))
            return False
        self.settings.remember_folder(path)
        key = f"file:{path}"
        self._meshes[key] = mesh
        i = self.mesh_combo.findData(key)
        if i < 0:
            self.mesh_combo.addItem(Path(path).name, key)
            i = self.mesh_combo.count() - 1
        if self.mesh_combo.currentIndex() == i:
            self._mesh_changed()
        else:
            self.mesh_combo.setCurrentIndex(i)
        self.status.emit(f"Loaded mesh {path} ({len(mesh.triangles):,} triangles)", 5000)
        return True

    # ---- settings, events, closing -------------------------------------------------------
    def restore(self, s: Settings) -> None:
        mesh = s.get("view/mesh", "plane", str)
        mesh = mesh if mesh in MESHES else "plane"  # loaded files are not reopened
        i = self.mesh_combo.findData(mesh)
        if i > 0:
            self.mesh_combo.setCurrentIndex(i)
        i = self.layout_combo.findData(s.get("view/layout", "compare", str))
        if i > 0:
            self.layout_combo.setCurrentIndex(i)
        self.set_light(s.get("scene/azimuth", 225, int), s.get("scene/elevation", 45, int))
        i = self.scene_mode_combo.findData(s.get("scene/mode", "nearest", str))
        if i >= 0:
            self.scene_mode_combo.setCurrentIndex(i)
        i = self.texture_combo.findData(s.get("scene/texture", 256, int))
        if i >= 0:
            self.texture_combo.setCurrentIndex(i)
        self.fill.setValue(s.get("scene/fill", round(100 * DEFAULT_FILL), int))
        self.shared_scale.setChecked(s.get("view/shared_scale", True, bool))
        self.set_scene_mode(s.get("scene/on", False, bool))

    def save(self, s: Settings) -> None:
        s.set("view/mesh", self.mesh_combo.currentData())
        s.set("view/layout", self.layout_combo.currentData())
        s.set("scene/on", self.scene.scene_mode)
        s.set("scene/azimuth", self.light_az.value())
        s.set("scene/elevation", self.light_el.value())
        s.set("scene/mode", self.scene_mode_combo.currentData())
        s.set("scene/texture", self.texture_combo.currentData())
        s.set("scene/fill", self.fill.value())
        s.set("view/shared_scale", self.shared_scale.isChecked())

    def eventFilter(self, obj: QObject, event: QEvent) -> bool:  # noqa: N802
        if obj is self.plotter and event.type() == QEvent.Type.Resize and not self._closed:
            QTimer.singleShot(0, self._refit)
        return False

    def _refit(self) -> None:
        if not self._closed:
            self.scene.fit_camera()
            self.scene.render()

    def close_view(self) -> None:
        """Stop listening to the camera and close the 3-D widget (idempotent)."""
        if self._closed:
            return
        self._closed = True
        self._timer.stop()
        self.scene.on_camera_changed = None
        self.scene.close()
