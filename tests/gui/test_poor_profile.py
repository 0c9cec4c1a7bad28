"""The wizard saves a profile whose quality verdict is fail only after a confirmation (the
app's --accept-poor) that says what ``magcal calibrate`` says when it refuses it (the failed
checks and their remedies) and that the file is marked fail."""

from __future__ import annotations

import json
import subprocess
import sys

import pytest
from PySide6.QtWidgets import QMessageBox

from magcal.simulate import SimulationConfig, simulate

from .conftest import REPO

pytestmark = pytest.mark.gui


@pytest.fixture(scope="module")
def noisy_recording(tmp_path_factory):
    """A field 15 % noisy: every method calibrates, every verdict is fail (residual)."""
    recording, _ = simulate(SimulationConfig(duration_s=30.0, mag_noise_rel=0.15), seed=3)
    return recording.save(tmp_path_factory.mktemp("poor") / "noisy.csv")


def cli_refusal(recording, tmp_path) -> str:
    done = subprocess.run([sys.executable, "-m", "magcal", "calibrate", str(recording),
                           "--method", "refined", "-o", str(tmp_path / "cli.json")],
                          capture_output=True, text=True, cwd=REPO)
    assert done.returncode != 0 and done.stderr.count("\n") == 1, done.stderr
    return done.stderr.strip().removeprefix("magcal calibrate: ")


def test_saving_a_failed_profile_says_what_the_cli_says(make_window, qtbot, monkeypatch,
                                                        noisy_recording, tmp_path):
    window = make_window(autoconnect=False)
    window.open_recording(noisy_recording)
    qtbot.waitUntil(lambda: window.stack.currentWidget() is window.results_page, timeout=60000)
    results = window.results_page
    results.method.setCurrentIndex(results.method.findData("refined"))
    results.all_methods.setChecked(False)
    asked, answer = [], [QMessageBox.StandardButton.No]
    monkeypatch.setattr(QMessageBox, "warning",
                        lambda parent, title, text, *a: asked.append(text) or answer[0])
    assert results.save_profiles(tmp_path) == []  # declined: nothing written
    assert not list(tmp_path.glob("*.json"))
    text = asked[0]
    said = cli_refusal(noisy_recording, tmp_path)
    assert said.startswith("refined refused: quality verdict fail: residual RMS")
    assert said in text, (said, text)  # the failed check, its remedy, as the CLI says it
    assert "calibrate away from metal" in text
    assert "--accept-poor" in text and "marked 'fail'" in text
    answer[0] = QMessageBox.StandardButton.Yes
    saved = results.save_profiles(tmp_path)
    assert len(saved) == 1 and len(asked) == 2
    assert json.loads(saved[0].read_text())["quality"]["verdict"] == "fail"
