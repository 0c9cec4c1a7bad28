"""Segments by OpenSim's names in every field and on the body map, the 3D view drawing the
segment the unit is on (issue 19 fault 7), and the set window's cards: neutral, readable rotation
bars and a page the cards fill (fault 8)."""

from __future__ import annotations

import itertools

import numpy as np
import pytest
from PySide6.QtCore import QPointF
from PySide6.QtGui import QColor, QImage, QPalette
from PySide6.QtWidgets import QApplication

from magcal.segments import OPENSIM_BODIES
from magcal_studio.widgets import orientation3d as scene
from magcal_studio.widgets.segment_picture import SegmentField, segment_and_side

pytestmark = pytest.mark.gui


def pixels(widget) -> np.ndarray:
    image = widget.grab().toImage().convertToFormat(QImage.Format.Format_RGB32)
    raw = np.frombuffer(image.constBits(), np.uint8, image.sizeInBytes())
    bgr = raw.reshape(image.height(), -1, 4)[:, :image.width(), :3]
    return bgr[..., ::-1].copy()  # RGB32 is stored B, G, R, A


def contrast(a: QColor, b: QColor) -> float:
    """WCAG contrast ratio of two colours."""
    def luminance(colour: QColor) -> float:
        channels = np.array([colour.redF(), colour.greenF(), colour.blueF()])
        linear = np.where(channels <= 0.03928, channels / 12.92, ((channels + 0.055) / 1.055)
                          ** 2.4)
        return float(linear @ [0.2126, 0.7152, 0.0722])
    high, low = sorted((luminance(a), luminance(b)), reverse=True)
    return (high + 0.05) / (low + 0.05)


# -- segment names --------------------------------------------------------------------------
def test_segment_fields_offer_opensim_bodies_with_the_operators_words(make_window, qtbot):
    field = SegmentField()
    qtbot.addWidget(field)
    names = [field.itemData(i) for i in range(field.count())]
    assert names[:len(OPENSIM_BODIES)] == [b.name for b in OPENSIM_BODIES]
    assert field.itemText(names.index("femur_r")) == "femur_r \u2014 right thigh"
    assert field.itemText(names.index("pelvis")) == "pelvis"
    for name in names:  # each offered body is one the guidance can ask motion for
        assert segment_and_side(name)[0], name
    window = make_window(autoconnect=False)
    window.next_button.click()  # the session page (no connection needed to look at it)
    page = window.session_page
    page.segment.setCurrentIndex(page.segment.findData("tibia_r"))
    details = window.context.session
    assert (details.segment, details.side, details.body) == ("shank", "right", "tibia_r")
    assert details.subject()["segment"] == "tibia_r"
    assert details.segment_label == "right shank"  # the operator's words stay for people


def test_body_map_names_the_segment_under_the_pointer_and_the_selected_one(make_set_window,
                                                                           qtbot):
    window = make_set_window(2)
    body_map = window.setup.body_map
    _, _, a, b = next(s for s in body_map._segments() if s[:2] == ("thigh", "left"))
    qtbot.mouseMove(body_map, ((a + b) / 2).toPoint())
    qtbot.waitUntil(lambda: body_map.toolTip().startswith("femur_l \u2014 left thigh"),
                    timeout=2000)
    window.setup.table.selectRow(1)
    assert window.setup.members()[1].body == "femur_l"
    assert body_map._caption().splitlines() == ["athlete seen from the front",
                                                "femur_l \u2014 left thigh"]
    segment_cell = window.setup.table.cellWidget(0, 1)
    assert isinstance(segment_cell, SegmentField) and segment_cell.body() == "pelvis"


# -- the 3D view ------------------------------------------------------------------------------
def test_every_segment_has_its_own_shape_in_the_painted_view(qtbot):
    view = scene.make_orientation_view(force_fallback=True)
    qtbot.addWidget(view)
    view.resize(360, 360)
    view.show()
    qtbot.waitExposed(view)
    drawn = {}
    for name in ("femur_l", "tibia_l", "calcn_l", "pelvis", "torso", "humerus_l", "radius_l",
                 "hand_l", "head"):
        view.set_segment(name)
        drawn[name] = pixels(view)
    for (a, image_a), (b, image_b) in itertools.combinations(drawn.items(), 2):
        assert np.any(image_a != image_b, axis=2).mean() > 0.003, f"{a} looks like {b}"


def size_of(shape) -> np.ndarray:
    corners = np.vstack([block.corners() for block in shape])
    return np.ptp(corners, axis=0)


def test_the_segment_shapes_taper_and_carry_the_unit_on_their_face():
    thigh = scene.SHAPES["thigh"][0].corners()
    top, bottom = thigh[thigh[:, 2] > 0], thigh[thigh[:, 2] < 0]
    assert np.ptp(bottom[:, 0]) < np.ptp(top[:, 0])  # narrower at the knee than at the hip
    for name, shape in scene.SHAPES.items():
        unit = scene.unit_block(shape)
        assert unit.centre[0] - unit.half[0] == pytest.approx(shape[0].surface_x(unit.centre[2])
                                                              ), name
        normals = scene.face_normals(shape[0].corners())
        assert np.allclose(np.linalg.norm(normals, axis=1), 1.0)
    assert scene.shape_name("left thigh") == scene.shape_name("femur_l") == "thigh"
    assert scene.segment_shape("racket") == scene.GENERIC_SHAPE  # free text: a plain block
    assert scene.WORLD_LABELS.count("N") == 1  # the triad's N: the one north marker
    pelvis, thigh, foot = (size_of(scene.SHAPES[n]) for n in ("pelvis", "thigh", "foot"))
    assert pelvis[1] > pelvis[2] and thigh[2] > 2 * thigh[1]  # a wide block; a long limb
    assert foot[0] > 2 * scene.SHAPES["foot"][0].half[0]  # the foot with its ankle


@pytest.mark.gl
def test_the_gl_view_draws_the_same_shapes_and_one_north(qtbot):
    if not scene.gl_available():
        pytest.skip("no OpenGL on this platform (offscreen): run under Xvfb")
    view = scene.make_orientation_view()
    qtbot.addWidget(view)
    view.resize(360, 360)
    view.show()
    qtbot.waitExposed(view)
    for name in ("pelvis", "hand_r", "calcn_l"):
        view.set_segment(name)
        assert len(view.blocks) == len(scene.segment_shape(name)) + 1  # and the unit
        frame = view.grabFramebuffer()
        assert not frame.isNull()
    assert [label.text for label in view.world_labels].count("N") == 1
    before = view.grabFramebuffer()
    view.set_segment("femur_l")
    assert view.grabFramebuffer() != before


# -- the set window's cards ------------------------------------------------------------------
@pytest.mark.parametrize("theme", ["light", "dark"])
def test_rotation_bars_are_neutral_named_and_readable(qtbot, theme):
    from magcal_studio.unit_set.cards import UnitCard
    from magcal_studio.widgets.theme import apply_theme
    app = QApplication.instance()
    previous_style, previous = app.style().name(), app.palette()
    apply_theme(app, theme)
    try:
        card = UnitCard("SIM-0001: pelvis")
        qtbot.addWidget(card)
        card.resize(300, 420)
        card.show()
        qtbot.waitExposed(card)
        palette = app.palette()
        for axis, bar in zip("xyz", card.axes, strict=True):
            assert bar.styleSheet() == ""  # the palette's progress colour: no red, green, blue
            bar.setValue(50)
            assert f"about body {axis}" in bar.text()
        assert contrast(palette.color(QPalette.ColorRole.Highlight),
                        palette.color(QPalette.ColorRole.HighlightedText)) >= 3.0
        assert contrast(palette.color(QPalette.ColorRole.Base),
                        palette.color(QPalette.ColorRole.Text)) >= 4.5
        bar = card.axes[0]
        image = pixels(bar)
        filled = image[bar.height() // 2, 4]  # inside the chunk, left of the text
        highlight = np.array(palette.color(QPalette.ColorRole.Highlight).getRgb()[:3])
        assert np.abs(filled.astype(int) - highlight).max() < 60
    finally:
        app.setStyle(previous_style)
        app.setPalette(previous)


@pytest.mark.parametrize("size", [(1280, 800), (1024, 640)])
def test_the_cards_fill_the_page(make_set_window, qtbot, size):
    from .test_unit_set import connect
    window = make_set_window(3)
    window.resize(*size)
    connect(window, qtbot)
    live = window.live
    qtbot.waitUntil(lambda: live.columns == 3, timeout=5000)  # side by side, no scrolling
    viewport = live.scroll.viewport()
    assert not live.scroll.verticalScrollBar().isVisible()
    for card in live.cards:
        bottom = card.mapTo(viewport, QPointF(0, card.height()).toPoint()).y()
        assert bottom > 0.9 * viewport.height(), "the card leaves the page below it empty"
    assert live.body_map.isVisible()
    card = live.cards[0]
    assert card.directions.isVisible() and card.trace.height() > 40
