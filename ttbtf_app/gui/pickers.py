"""Hemisphere pickers for the view and light direction (the BTF's sampled directions)."""

from __future__ import annotations

import math

import numpy as np
from qtpy.QtCore import QPointF, QRectF, QSize, Qt, Signal
from qtpy.QtGui import QColor, QKeyEvent, QMouseEvent, QPainter, QPaintEvent, QPen
from qtpy.QtWidgets import QSizePolicy, QWidget

from ttcore.btf import Directions

__all__ = ["DirectionPicker", "rings"]


#: Directions whose theta differ by at most this (degrees) share a ring of the arrow keys.
RING_TOLERANCE = 1.0


def rings(theta: np.ndarray, phi: np.ndarray) -> list[np.ndarray]:
    """Indices grouped into rings of (nearly) equal theta, inner first, each by phi.

    Any sampling works (81 Bonn directions, UBO2014's 151, a measured set with jitter):
    sorted thetas start a new ring where they jump by more than :data:`RING_TOLERANCE`.
    """
    theta, phi = np.asarray(theta, dtype=float), np.asarray(phi, dtype=float)
    order = np.argsort(theta, kind="stable")
    cuts = np.flatnonzero(np.diff(theta[order]) > RING_TOLERANCE) + 1
    return [r[np.argsort(phi[r], kind="stable")] for r in np.split(order, cuts)]


class DirectionPicker(QWidget):
    """The sampled directions drawn on the hemisphere seen from above (orthographic disk).

    Radius is ``sin(theta)``; azimuth ``phi`` turns from +x (right) towards +y (down), the
    BTF images' own axes, so a light drawn at the bottom lights the slice from its
    bottom (see :mod:`ttbtf_app.frames`, "One image convention"). Click
    a sample to choose it; Left/Right step along the ring (phi), Up/Down move to the
    nearest sample of the next ring inward/outward. The mirror direction (phi + 180) is
    drawn as a ring.

    Signals
    -------
    changed(int)
        The chosen index, emitted on every user or programmatic change.
    """

    changed = Signal(int)

    def __init__(self, title: str, directions: Directions, parent: QWidget | None = None,
                 colour: str = "#d62728") -> None:
        super().__init__(parent)
        self._title = title
        self._colour = QColor(colour)
        self._index = 0
        self._dirs = directions
        self._rings: list[np.ndarray] = []
        self.set_directions(directions)
        self.setFocusPolicy(Qt.FocusPolicy.StrongFocus)
        self.setMinimumSize(140, 150)
        self.setMaximumHeight(260)
        self.setSizePolicy(QSizePolicy.Policy.Expanding, QSizePolicy.Policy.Preferred)
        self._update_tooltip()

    # ---- model ---------------------------------------------------------------------
    @property
    def directions(self) -> Directions:
        return self._dirs

    def index(self) -> int:
        return self._index

    def set_directions(self, directions: Directions) -> None:
        self._dirs = directions
        self._rings = rings(directions.theta, directions.phi)
        self._index = min(self._index, len(directions) - 1)
        self.update()

    def set_index(self, index: int) -> None:
        index = int(index) % len(self._dirs)
        if index != self._index:
            self._index = index
            self._update_tooltip()
            self.update()
            self.changed.emit(index)

    def title_text(self) -> str:
        """The line above the disk: the chosen direction, shorter where the widget is narrow
        (never clipped at both ends)."""
        t, ph = self._dirs.theta[self._index], self._dirs.phi[self._index]
        fm = self.fontMetrics()
        for text in (f"{self._title}  #{self._index}  \u03b8 {t:.0f}\u00b0  \u03c6 {ph:.0f}\u00b0",
                     f"{self._title} #{self._index} \u03b8{t:.0f}\u00b0 \u03c6{ph:.0f}\u00b0"):
            if fm.horizontalAdvance(text) <= self.width() - 4:
                return text
        return f"{self._title} #{self._index}"

    def mirror_index(self) -> int:
        return int(self._dirs.mirror(self._index))

    def _update_tooltip(self) -> None:
        t, p = self._dirs.theta[self._index], self._dirs.phi[self._index]
        self.setToolTip(f"{self._title} direction: click a sample, or use the arrow keys "
                        f"(Left/Right along the ring, Up/Down between rings). Now #{self._index}:"
                        f" theta {t:.0f} deg, phi {p:.0f} deg (from +x towards +y, the "
                        "image's down); the ring marks the mirror.")

    def step(self, key: int) -> None:
        """Move as the arrow ``key`` (a Qt.Key) would."""
        ring_of = {int(i): k for k, r in enumerate(self._rings) for i in r}
        k = ring_of[self._index]
        ring = self._rings[k]
        pos = int(np.flatnonzero(ring == self._index)[0])
        if key in (Qt.Key.Key_Left, Qt.Key.Key_Right):
            delta = 1 if key == Qt.Key.Key_Right else -1
            self.set_index(int(ring[(pos + delta) % len(ring)]))
        elif key in (Qt.Key.Key_Up, Qt.Key.Key_Down):
            k2 = k - 1 if key == Qt.Key.Key_Up else k + 1
            if 0 <= k2 < len(self._rings):
                target = self._rings[k2]
                phi = self._dirs.phi[self._index]
                diff = np.abs((self._dirs.phi[target] - phi + 180) % 360 - 180)
                self.set_index(int(target[np.argmin(diff)]))

    # ---- geometry ------------------------------------------------------------------
    def _disk(self) -> tuple[QPointF, float]:
        top = 18.0
        side = max(10.0, min(self.width(), self.height() - top) - 12.0)
        centre = QPointF(self.width() / 2, top + 6 + side / 2)
        return centre, side / 2

    def point_of(self, index: int) -> QPointF:
        centre, radius = self._disk()
        t, p = math.radians(self._dirs.theta[index]), math.radians(self._dirs.phi[index])
        r = radius * math.sin(t)
        return QPointF(centre.x() + r * math.cos(p), centre.y() + r * math.sin(p))

    def index_at(self, pos: QPointF) -> int:
        pts = np.array([[self.point_of(i).x(), self.point_of(i).y()]
                        for i in range(len(self._dirs))])
        return int(np.argmin(np.sum((pts - [pos.x(), pos.y()]) ** 2, axis=1)))

    def sizeHint(self) -> QSize:  # noqa: N802
        return QSize(170, 185)

    # ---- events --------------------------------------------------------------------
    def mousePressEvent(self, event: QMouseEvent) -> None:  # noqa: N802
        if event.button() == Qt.MouseButton.LeftButton:
            self.setFocus()
            self.set_index(self.index_at(event.position()))

    def keyPressEvent(self, event: QKeyEvent) -> None:  # noqa: N802
        if event.key() in (Qt.Key.Key_Left, Qt.Key.Key_Right, Qt.Key.Key_Up, Qt.Key.Key_Down):
            self.step(event.key())
        else:
            super().keyPressEvent(event)

    def paintEvent(self, event: QPaintEvent) -> None:  # noqa: N802
        p = QPainter(self)
        p.setRenderHint(QPainter.RenderHint.Antialiasing)
        pal = self.palette()
        centre, radius = self._disk()
        p.setPen(pal.windowText().color())
        p.drawText(QRectF(0, 0, self.width(), 16), Qt.AlignmentFlag.AlignCenter, self.title_text())
        p.setBrush(QColor(245, 245, 240))
        p.setPen(QPen(QColor(120, 120, 120), 1))
        p.drawEllipse(centre, radius, radius)
        p.setBrush(Qt.BrushStyle.NoBrush)
        p.setPen(QPen(QColor(200, 200, 200), 1, Qt.PenStyle.DotLine))
        for deg in (30, 60):
            r = radius * math.sin(math.radians(deg))
            p.drawEllipse(centre, r, r)
        p.drawLine(QPointF(centre.x() - radius, centre.y()), QPointF(centre.x() + radius,
                                                                      centre.y()))
        p.drawLine(QPointF(centre.x(), centre.y() - radius), QPointF(centre.x(),
                                                                      centre.y() + radius))
        p.setPen(QPen(QColor(150, 150, 150), 1))
        p.drawText(QPointF(centre.x() + radius - 9, centre.y() - 3), "x")
        p.drawText(QPointF(centre.x() + 3, centre.y() + radius - 3), "y")
        dot = max(2.5, radius / 40)
        p.setPen(Qt.PenStyle.NoPen)
        p.setBrush(QColor(90, 90, 90))
        for i in range(len(self._dirs)):
            p.drawEllipse(self.point_of(i), dot, dot)
        mirror = self.mirror_index()
        p.setBrush(Qt.BrushStyle.NoBrush)
        p.setPen(QPen(self._colour, 1.5, Qt.PenStyle.DashLine))
        p.drawEllipse(self.point_of(mirror), dot * 2.4, dot * 2.4)
        p.setPen(QPen(self._colour.darker(130), 1))
        p.setBrush(self._colour)
        p.drawEllipse(self.point_of(self._index), dot * 2, dot * 2)
        if self.hasFocus():
            p.setPen(QPen(pal.highlight().color(), 1))
            p.setBrush(Qt.BrushStyle.NoBrush)
            p.drawRect(self.rect().adjusted(0, 0, -1, -1))
        p.end()
