"""Step 5: every calibration method on the saved recording, in a worker, with Cancel."""

from __future__ import annotations

import logging
from pathlib import Path

from PySide6.QtCore import Signal
from PySide6.QtWidgets import QHBoxLayout, QLabel, QProgressBar, QPushButton

from .. import tasks
from .base import Page

log = logging.getLogger("magcal_studio")


class ComputePage(Page):
    title = "Compute the calibration"
    computed = Signal(object)  # tasks.SessionResult

    def __init__(self, context, parent=None):
        super().__init__(context, parent)
        self.recording_path: Path | None = None
        self.progress = QProgressBar(maximum=100)
        self.status = QLabel(wordWrap=True)
        self.cancel_button = QPushButton("Cancel")
        self.cancel_button.clicked.connect(self.cancel)
        self.again_button = QPushButton("Compute &again")
        self.again_button.clicked.connect(self.start)
        self.redo_button = QPushButton("&Record the motion again")
        self.redo_button.clicked.connect(lambda: self.go_to.emit("Hold still"))
        buttons = QHBoxLayout()
        for button in (self.cancel_button, self.again_button, self.redo_button):
            buttons.addWidget(button)
        buttons.addStretch(1)
        self.body.addWidget(self.progress)
        self.body.addWidget(self.status)
        self.body.addLayout(buttons)
        self.body.addStretch(1)
        self.job = None
        self.outcome = ""  # "", "running", "done", "failed", "cancelled"

    def entered(self) -> None:
        if self.outcome != "done":
            self.start()

    def set_recording(self, path: Path) -> None:
        self.recording_path, self.outcome = Path(path), ""

    def start(self) -> None:
        if self.job or not self.recording_path:
            return
        methods = ", ".join(tasks.method_label(m) for m in tasks.METHOD_IDS)
        self.say(f"Computing {methods} from {self.recording_path.name}. The athlete may relax.")
        self.outcome = "running"
        self.progress.setValue(0)
        self._buttons(running=True)
        self.job = self.context.jobs.start(
            tasks.compute_session, self.recording_path,
            on={"progress": self._on_progress, "finished": self._on_finished,
                "failed": self._on_failed, "cancelled": self._on_cancelled,
                "done": self._on_done})

    def cancel(self) -> None:
        if self.job:
            self.job.cancel()
            self.status.setText("Cancelling after the current step...")

    def _buttons(self, running: bool) -> None:
        self.cancel_button.setEnabled(running)
        self.again_button.setEnabled(not running)
        self.redo_button.setEnabled(not running)

    def _on_progress(self, percent: int, text: str) -> None:
        self.progress.setValue(percent)
        self.status.setText(text)

    def _on_finished(self, result) -> None:
        self.outcome = "done"
        self.context.messages.hide()  # an earlier refusal is not about these results
        for method, reason in result.refusals.items():
            self.context.messages.show_message(
                f"{tasks.method_label(method)} refused: {reason}", "warn")
        self.status.setText("Done.")
        self.computed.emit(result)

    def _on_failed(self, message: str) -> None:
        self.outcome = "failed"
        self.status.setText(f"The calibration was refused: {message}")
        self.say("This recording cannot be calibrated (reason below): press 'Record the motion "
                 "again' and follow the hints.")
        self.context.messages.show_message(message, "error")

    def _on_cancelled(self) -> None:
        self.outcome = "cancelled"
        self.status.setText("Cancelled: nothing was computed. The recording is kept: press "
                            "'Compute again' or 'Record the motion again'.")
        log.info("computation cancelled")

    def _on_done(self) -> None:
        self.job = None
        self._buttons(running=False)
