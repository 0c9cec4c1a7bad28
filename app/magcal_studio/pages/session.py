"""Step 2: who and what is being calibrated."""

from __future__ import annotations

from dataclasses import dataclass

from PySide6.QtWidgets import QFormLayout, QHBoxLayout, QLineEdit

from magcal.guidance import SIDED_SEGMENTS

from ..widgets.segment_picture import SegmentField, SegmentPicture, athlete_words, body_name
from .base import Page


@dataclass
class SessionDetails:
    athlete_id: str = ""
    segment: str = "forearm"
    side: str = "left"
    unit_id: str = ""

    @property
    def segment_label(self) -> str:
        """``left forearm`` (the operator's words); axial segments have no side."""
        return athlete_words(self.segment, self.side)

    @property
    def body(self) -> str:
        """``radius_l``: the OpenSim body name written into the recording's ``# segment:``."""
        return body_name(self.segment, self.side)

    @property
    def sided(self) -> bool:
        return self.segment in SIDED_SEGMENTS

    def subject(self) -> dict:
        return {"athlete_id": self.athlete_id, "segment": self.body}


class SessionPage(Page):
    title = "Session details"

    def __init__(self, context, parent=None):
        super().__init__(context, parent)
        self.say("Enter the athlete id, the body segment the sensor is strapped to (by the "
                 "name OpenSim's models give it), and the id written on the sensor unit.")
        self.athlete = QLineEdit(placeholderText="e.g. A017")
        self.segment = SegmentField()
        self.segment.set_segment(context.session.segment, context.session.side)
        self.unit_id = QLineEdit(placeholderText="e.g. IMU-07")
        form = QFormLayout()
        form.addRow("Athlete id", self.athlete)
        form.addRow("Body segment", self.segment)
        form.addRow("Sensor unit id", self.unit_id)
        self.picture = SegmentPicture()
        row = QHBoxLayout()
        row.addLayout(form, 1)
        row.addWidget(self.picture, 1)
        self.body.addLayout(row, 1)
        for signal in (self.athlete.textChanged, self.segment.currentIndexChanged,
                       self.unit_id.textChanged):
            signal.connect(self._update)
        self._update()

    def entered(self) -> None:
        """The unit id the unit gave (an MTi's DeviceID, a Shimmer's name...), unless one is
        entered."""
        unit = self.context.unit
        said = unit.acquisition.device_info.get("unit_id", "") if unit.acquisition else ""
        if not self.unit_id.text() and (said or unit.is_simulated):
            self.unit_id.setText(said or "SIM-0001")

    def _update(self) -> None:
        details = self.context.session
        details.athlete_id = self.athlete.text().strip()
        segment, side = self.segment.segment_and_side()
        details.segment, details.side = segment, side or details.side  # the side stays put
        details.unit_id = self.unit_id.text().strip()
        self.picture.set_segment(details.segment, details.side if details.sided else "")

    def ready_to_leave(self) -> str:
        missing = [name for name, value in (("athlete id", self.context.session.athlete_id),
                                            ("sensor unit id", self.context.session.unit_id))
                   if not value]
        return f"enter the {' and the '.join(missing)}" if missing else ""
