"""Render ``resources/icons/magcal.svg`` to the raster icons the bundle needs.

Usage: ``python packaging/render_icon.py OUT_DIR`` writes ``magcal-studio.png`` (Linux
desktop entry) and ``magcal-studio.ico`` (Windows; Qt's ICO writer stores one 256 px image,
which Windows scales down for small views).
macOS takes the PNG: PyInstaller converts it to ``.icns`` when Pillow is installed.
Qt draws the icon itself, so the build needs no image tool beyond PySide6.
"""

from __future__ import annotations

import sys
from pathlib import Path

from PySide6.QtCore import Qt
from PySide6.QtGui import QGuiApplication, QImage, QPainter
from PySide6.QtSvg import QSvgRenderer

SVG = Path(__file__).resolve().parent.parent / "resources" / "icons" / "magcal.svg"
SIZE = 256


def render(renderer: QSvgRenderer, size: int) -> QImage:
    image = QImage(size, size, QImage.Format.Format_ARGB32)
    image.fill(Qt.GlobalColor.transparent)
    painter = QPainter(image)
    renderer.render(painter)
    painter.end()
    return image


def main(out_dir: str) -> int:
    _app = QGuiApplication.instance() or QGuiApplication(["render_icon", "-platform", "offscreen"])
    renderer = QSvgRenderer(str(SVG))
    if not renderer.isValid():
        raise SystemExit(f"render_icon: {SVG} is not a valid SVG: fix the file")
    out = Path(out_dir)
    out.mkdir(parents=True, exist_ok=True)
    image = render(renderer, SIZE)
    for name in ("magcal-studio.png", "magcal-studio.ico"):
        if not image.save(str(out / name)):
            raise SystemExit(f"render_icon: Qt could not write {out / name}: "
                             "check the imageformats plugins of PySide6")
    return 0


if __name__ == "__main__":
    raise SystemExit(main(sys.argv[1]))
