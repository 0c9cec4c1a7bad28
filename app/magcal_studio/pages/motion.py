"""Step 4: the calibration motion, with live guidance.

Every ``GUIDANCE_MS`` the motion so far goes to a worker (:func:`magcal.guidance.assess`),
every ``LIVE_FIT_MS`` method 1 runs on it in another; the page shows what they return:
rotation per body axis, field-direction coverage, the converging parameters, readiness.
"""

from __future__ import annotations

import logging

from PySide6.QtCore import QTimer, Signal
from PySide6.QtWidgets import (
    QGridLayout,
    QGroupBox,
    QHBoxLayout,
    QLabel,
    QProgressBar,
    QPushButton,
    QVBoxLayout,
)

from magcal.guidance import MOTION_PHRASES, ROTATION_TARGET_DEG, Guidance, instructions

from .. import tasks
from ..widgets.badge import Badge
from ..widgets.coverage import CoverageView
from ..widgets.plots import LiveEstimatePlot
from ..widgets.segment_picture import SegmentPicture
from .base import Page

log = logging.getLogger("magcal_studio")
GUIDANCE_MS = 500
# The first phases rotate about one axis at a time: the motion cannot be calibrated then, and
# saying so in red would scold an athlete doing exactly what was asked. Only after this long
# is "cannot calibrate yet" a problem worth showing.
GRACE_S = 20.0
LIVE_FIT_MS = 2000


class MotionPage(Page):
    title = "Calibration motion"
    stopped = Signal()  # the operator ended the motion (or the unit went away)

    def __init__(self, context, parent=None):
        super().__init__(context, parent)
        self.picture = SegmentPicture()
        self.elapsed = Badge("0 s recorded", widest="000 s recorded")
        self.readiness = Badge("starting", widest="calibratable, keep moving")
        self.hint = QLabel(wordWrap=True)
        font = self.hint.font()
        font.setPointSizeF(font.pointSizeF() * 1.4)
        font.setBold(True)
        self.hint.setFont(font)
        self.reason = QLabel(wordWrap=True)  # why the motion so far cannot be calibrated
        self.stop_button = QPushButton("&Stop and compute")
        self.stop_button.clicked.connect(self.stop)
        self.axis_bars = [QProgressBar(maximum=100, format="%p %") for _ in range(3)]
        self.axis_labels = [QLabel() for _ in range(3)]
        self.coverage = CoverageView()
        self.coverage_label = QLabel()
        self.live = LiveEstimatePlot()
        self.live.layout_widget.setMinimumHeight(200)  # two plots, their titles and legend
        self.guidance: Guidance | None = None
        self.calibration = None  # the latest live method-1 result
        self._build()
        self._guidance_timer = QTimer(self, interval=GUIDANCE_MS, timeout=self._request_guidance)
        self._fit_timer = QTimer(self, interval=LIVE_FIT_MS, timeout=self._request_fit)
        self._jobs = {"guidance": None, "fit": None}
        self.running = False
        self.validation = False  # set by the window: this motion validates the calibrations
        context.unit.disconnected.connect(self._on_disconnected)

    def _build(self) -> None:
        rotation = QGroupBox(f"Rotation about each body axis (target {ROTATION_TARGET_DEG:.0f} "
                             "deg each)")
        grid = QGridLayout(rotation)
        for axis, (bar, label) in enumerate(zip(self.axis_bars, self.axis_labels, strict=False)):
            grid.addWidget(label, axis, 0)
            grid.addWidget(bar, axis, 1)
        coverage = QGroupBox("Field directions seen (100 regions)")
        box = QVBoxLayout(coverage)
        box.addWidget(self.coverage, 1)
        box.addWidget(self.coverage_label)
        live = QGroupBox("Method 1, re-run on the motion so far")
        QVBoxLayout(live).addWidget(self.live)
        status = QHBoxLayout()
        for widget in (self.elapsed, self.readiness):
            status.addWidget(widget)
        status.addStretch(1)
        status.addWidget(self.stop_button)
        left = QVBoxLayout()
        left.addWidget(self.picture, 1)
        right = QVBoxLayout()
        right.addWidget(rotation)
        row = QHBoxLayout()
        row.addWidget(coverage, 1)
        row.addWidget(live, 2)
        right.addLayout(row, 1)
        columns = QHBoxLayout()
        columns.addLayout(left, 1)
        columns.addLayout(right, 4)
        self.body.addWidget(self.hint)
        self.body.addWidget(self.reason)
        self.body.addLayout(status)
        self.body.addLayout(columns, 1)

    # -- life cycle ---------------------------------------------------------------------------
    def entered(self) -> None:
        details = self.context.session
        self.picture.set_segment(details.segment, details.side
                                 if details.segment_label != details.segment else "")
        for label, phrase in zip(self.axis_labels, MOTION_PHRASES[details.segment], strict=False):
            label.setText(phrase)
        self.say(instructions(details.segment))
        self.hint.setText(MOTION_PHRASES[details.segment][0].capitalize() + ".")
        self.guidance, self.calibration = None, None
        self.reason.clear()
        self.live.reset()
        self.coverage.set_counts(self.coverage.counts * 0)
        for bar in self.axis_bars:
            bar.setValue(0)
        self.readiness.set("keep moving", "idle")
        self.readiness.setToolTip("")
        self.heading.setText("Validation motion" if self.validation else self.title)
        self.stop_button.setText("&Stop and validate" if self.validation else
                                 "&Stop and compute")
        # A validation motion is scored only once it has the rotations a calibration needs:
        # stopping earlier would give a Table 2 of too little motion.
        self.stop_button.setEnabled(not self.validation)
        self.stop_button.setToolTip("available once the badge says 'ready'" if
                                    self.validation else "")
        self.running = True
        for timer in (self._guidance_timer, self._fit_timer):
            timer.start()

    def leaving(self) -> None:
        self.running = False
        for timer in (self._guidance_timer, self._fit_timer):
            timer.stop()
        for job in self._jobs.values():
            if job:
                job.cancel()

    def stop(self) -> None:
        """End the motion: the recording is closed and the compute step starts."""
        self.leaving()
        self.context.unit.stop_recording()
        if self.guidance and not self.guidance.can_calibrate:
            self.context.messages.show_message(
                f"this motion cannot be calibrated: {self.guidance.reason}", "warn")
        self.stopped.emit()

    def _on_disconnected(self, message: str) -> None:
        if not self.running:
            return
        self.leaving()
        kept = self.context.unit.session.samples
        self.context.messages.show_message(
            f"{message}; the {kept} samples recorded so far are kept on disk: press 'Compute "
            "with what was recorded' or record again", "error")
        self.readiness.set("unit disconnected", "fail")
        self.stop_button.setText("Compute with what was &recorded")

    # -- live analysis ------------------------------------------------------------------------
    def _motion_so_far(self):
        return self.context.unit.session.recording()

    def _request_guidance(self) -> None:
        if self._jobs["guidance"] or not self.context.unit.session.samples:
            return
        self._jobs["guidance"] = self.context.jobs.start(
            tasks.live_guidance, self._motion_so_far(), self.context.session.segment,
            self.calibration, on={"finished": self.show_guidance, "failed": self._live_failed,
                                  "done": lambda: self._jobs.update(guidance=None)})

    def _request_fit(self) -> None:
        if self._jobs["fit"] or not (self.guidance and self.guidance.can_calibrate):
            return
        self._jobs["fit"] = self.context.jobs.start(
            tasks.live_method1, self._motion_so_far(),
            on={"finished": self.show_fit, "failed": self._live_failed,
                "done": lambda: self._jobs.update(fit=None)})

    def _live_failed(self, message: str) -> None:
        self.readiness.set("cannot calibrate yet", "fail")
        self.readiness.setToolTip(message)
        log.warning("live analysis: %s", message)

    def show_guidance(self, guidance: Guidance) -> None:
        if not self.running:
            return  # arrived after the motion ended
        self.guidance = guidance
        self.elapsed.set(f"{guidance.duration_s:.0f} s recorded", "idle")
        for bar, fraction, degrees in zip(self.axis_bars, guidance.rotation_fraction,
                                          guidance.rotation_deg, strict=False):
            bar.setValue(int(100 * fraction))
            bar.setToolTip(f"{degrees:.0f} deg")
        self.coverage.set_counts(guidance.coverage)
        self.coverage_label.setText(f"{guidance.covered_percent:.0f} % of the regions" if
                                    self.calibration else "coverage appears once method 1 has a "
                                    "first estimate")
        self.hint.setText(guidance.hint)
        early = guidance.duration_s < GRACE_S
        self.reason.setText("" if guidance.can_calibrate or early else
                            f"Cannot calibrate yet: {guidance.reason}.")
        self.readiness.setToolTip("" if guidance.can_calibrate else guidance.reason)
        if guidance.ready:
            self.readiness.set("ready: you can stop", "pass")
            self.stop_button.setEnabled(True)
            self.stop_button.setDefault(True)
        elif guidance.can_calibrate:
            self.readiness.set("calibratable, keep moving", "warn")
        elif early:
            self.readiness.set("keep moving", "idle")
        else:
            self.readiness.set("cannot calibrate yet", "fail")

    def show_fit(self, calibration) -> None:
        if calibration is None or not self.running:
            return
        self.calibration = calibration
        self.live.add(calibration.quality["duration_s"], calibration)
