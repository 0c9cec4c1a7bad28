"""Step 2: who and what is being calibrated."""

from __future__ import annotations

from dataclasses import dataclass

from PySide6.QtWidgets import QComboBox, QFormLayout, QHBoxLayout, QLineEdit

from magcal.guidance import SEGMENTS, SIDED_SEGMENTS

from ..widgets.segment_picture import SegmentPicture
from .base import Page

SIDES = ("left", "right")


@dataclass
class SessionDetails:
    athlete_id: str = ""
    segment: str = "forearm"
    side: str = "left"
    unit_id: str = ""

    @property
    def segment_label(self) -> str:
        """``left forearm``; axial segments have no side."""
        return f"{self.side} {self.segment}" if self.segment in SIDED_SEGMENTS else self.segment

    def subject(self) -> dict:
        return {"athlete_id": self.athlete_id, "segment": self.segment_label}


class SessionPage(Page):
    title = "Session details"

    def __init__(self, context, parent=None):
        super().__init__(context, parent)
        self.say("Enter the athlete id, the body segment the sensor is strapped to, and the "
                 "id written on the sensor unit.")
        self.athlete = QLineEdit(placeholderText="e.g. A017")
        self.segment = QComboBox()
        self.segment.addItems(SEGMENTS)
        self.segment.setCurrentText(context.session.segment)
        self.side = QComboBox()
        self.side.addItems(SIDES)
        self.unit_id = QLineEdit(placeholderText="e.g. IMU-07")
        form = QFormLayout()
        form.addRow("Athlete id", self.athlete)
        form.addRow("Body segment", self.segment)
        form.addRow("Side", self.side)
        form.addRow("Sensor unit id", self.unit_id)
        self.picture = SegmentPicture()
        row = QHBoxLayout()
        row.addLayout(form, 1)
        row.addWidget(self.picture, 1)
        self.body.addLayout(row, 1)
        for signal in (self.athlete.textChanged, self.segment.currentTextChanged,
                       self.side.currentTextChanged, self.unit_id.textChanged):
            signal.connect(self._update)
        self._update()

    def entered(self) -> None:
        unit = self.context.unit
        if not self.unit_id.text() and unit.is_simulated:
            self.unit_id.setText("SIM-0001")

    def _update(self) -> None:
        details = self.context.session
        details.athlete_id = self.athlete.text().strip()
        details.segment = self.segment.currentText()
        details.side = self.side.currentText()
        details.unit_id = self.unit_id.text().strip()
        self.side.setEnabled(details.segment in SIDED_SEGMENTS)
        self.picture.set_segment(details.segment,
                                 details.side if details.segment in SIDED_SEGMENTS else "")

    def ready_to_leave(self) -> str:
        missing = [name for name, value in (("athlete id", self.context.session.athlete_id),
                                            ("sensor unit id", self.context.session.unit_id))
                   if not value]
        return f"enter the {' and the '.join(missing)}" if missing else ""
