"""Step 3: hold still for a few seconds; movement starts the count again.

The recording starts here (a still start helps the filter); the simulated unit restarts its
scripted motion, which begins still, as an athlete following the instructions would.
"""

from __future__ import annotations

from datetime import datetime

from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QProgressBar

from magcal.errors import InputError
from magcal.guidance import HOLD_STILL_S, still_seconds

from .. import settings
from ..widgets.segment_picture import SegmentPicture
from .base import Page

CHECK_MS = 100
TAIL_S = HOLD_STILL_S + 1.0  # enough samples to judge the last HOLD_STILL_S seconds


def new_recording_path(unit_id: str, suffix: str = ""):
    stamp = datetime.now().strftime("%Y%m%d-%H%M%S")
    return settings.recordings_dir() / f"{unit_id or 'unit'}_{stamp}{suffix}.csv"


class StillPage(Page):
    title = "Hold still"

    def __init__(self, context, parent=None):
        super().__init__(context, parent)
        self.progress = QProgressBar(maximum=100, format="held still: %p %")
        self.picture = SegmentPicture()
        self.body.addWidget(self.progress)
        self.body.addWidget(self.picture, 1)
        self.moved = 0  # how many times the athlete moved too early
        self._timer = QTimer(self, interval=CHECK_MS, timeout=self.check)

    def entered(self) -> None:
        self.moved = 0
        unit, details = self.context.unit, self.context.session
        unit.restart_simulated()
        try:
            unit.start_recording(new_recording_path(details.unit_id),
                                 {"unit_id": details.unit_id, "athlete_id": details.athlete_id,
                                  "segment": details.body,  # OpenSim's name: femur_l
                                  "side": details.side if details.sided else ""})
            # model, mag_unit, rate...: the acquisition's (what the unit said in its handshake)
        except InputError as exc:
            self.context.messages.show_message(str(exc), "error")
            return
        self.picture.set_segment(details.segment, details.side if details.sided else "")
        self.say(self._hold_still(details.segment_label))
        self.progress.setValue(0)
        self._timer.start()

    @staticmethod
    def _hold_still(segment: str) -> str:
        return f"Hold the {segment} completely still for {HOLD_STILL_S:.0f} seconds."

    def leaving(self) -> None:
        self._timer.stop()

    def check(self) -> None:
        if not self.context.unit.recording_active:
            self._timer.stop()
            return
        samples = self.context.unit.latest(TAIL_S)
        if samples is None or len(samples) < 2:
            return
        still = still_seconds(samples.to_recording())
        if still == 0.0 and self.progress.value() > 0:
            self.moved += 1
            self.say("It moved. " + self._hold_still(self.context.session.segment_label))
        self.progress.setValue(int(100 * min(still / HOLD_STILL_S, 1.0)))
        if still >= HOLD_STILL_S:
            self._timer.stop()
            self.advance.emit()
