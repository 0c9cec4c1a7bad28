"""One connect flow for any unit (issue 17 item 4): the connect page and the set window list
the units by device name, Detect asks the unit on the chosen port only, the whole guided
calibration runs on an emulated Xsens MTi and an emulated Shimmer3 (both answer their
handshakes as the devices do), a set of mixed units records, computes and exports, its
recordings name OpenSim's bodies so that ``magcal posture --format opensense`` takes them, and
a set card reconnects its unit while the others go on."""

from __future__ import annotations

import subprocess
import sys

import pytest

from magcal.device import PROTOCOL_LABELS, PROTOCOLS, EmulatedUnit
from magcal.recording import load_recording
from magcal.sensors import load_sensor
from magcal_studio.unit import protocol_text

from .conftest import REPO
from .test_flow import MOTION_TIMEOUT_MS, start_session
from .test_unit_set import CONNECT_TIMEOUT_MS, check_set, compute, connect, ready
from .test_unit_set import MOTION_TIMEOUT_MS as SET_MOTION_TIMEOUT_MS

pytestmark = pytest.mark.gui
HANDSHAKE_UNITS = ("xsens-mtdata2", "shimmer3")
DETECT_TIMEOUT_MS = 20000


def test_units_are_listed_by_device_name_with_the_baud_rate_where_it_matters(make_window):
    page = make_window(autoconnect=False).connect_page
    shown = [page.protocol.itemText(i) for i in range(page.protocol.count())]
    assert shown == [protocol_text(p) for p in PROTOCOLS]
    assert "Xsens / Movella MTi (Xbus, MTData2), 115200 baud" in shown
    assert "Shimmer3 (LogAndStream), 115200 baud" in shown
    assert PROTOCOL_LABELS["binary-v1"] in shown  # a USB serial lab unit: no baud rate
    page.protocol.set_protocol("shimmer3")
    assert load_sensor(page.sensor.currentText()).protocol == "shimmer3"  # follows the unit


@pytest.mark.parametrize("protocol", HANDSHAKE_UNITS)
def test_detect_asks_the_chosen_port_only_and_picks_the_unit(make_window, qtbot, protocol):
    window = make_window(autoconnect=False)
    page = window.connect_page
    with EmulatedUnit(protocol, seed=3).start() as unit, \
            EmulatedUnit(protocol, seed=4).start() as other:
        page.port.setEditText(unit.port)
        page.detect_button.click()
        assert page.detecting and not page.detect_button.isEnabled()  # on a worker
        qtbot.waitUntil(lambda: not page.detecting, timeout=DETECT_TIMEOUT_MS)
        assert page.protocol.protocol() == protocol
        assert unit.unit_id in page.found.text(), page.found.text()
        assert load_sensor(page.sensor.currentText()).protocol == protocol
        assert other.stats.replies == 0, "the unit on the other port was never asked"
    page.select_simulated()
    page.detect_button.click()
    assert window.messages.level == "warn" and "simulated unit" in window.messages.text


def test_detect_names_a_port_that_does_not_open(make_window, qtbot, tmp_path):
    window = make_window(autoconnect=False)
    page = window.connect_page
    page.port.setEditText(str(tmp_path / "ttyUSB9"))
    page.detect_button.click()
    qtbot.waitUntil(lambda: not page.detecting, timeout=DETECT_TIMEOUT_MS)
    assert window.messages.level == "error" and "ttyUSB9" in window.messages.text


@pytest.mark.parametrize("protocol", HANDSHAKE_UNITS)
def test_guided_calibration_on_an_emulated_unit(make_window, qtbot, protocol, screenshot):
    """Connect (the unit answers its handshake in the reader thread), session, hold still,
    the guided motion until "ready", compute: the recording holds what the unit said."""
    window = make_window(autoconnect=False)
    page = window.connect_page
    page.select_simulated()
    page.protocol.set_protocol(protocol)
    page.toggle_connection()
    assert page.state.text() in ("connecting", "connected")
    qtbot.waitUntil(lambda: page.state.text() == "connected", timeout=CONNECT_TIMEOUT_MS)
    said = window.context.unit.acquisition.device_info["unit_id"]
    assert said in page.found.text()  # what the unit answered to its handshake
    qtbot.waitUntil(lambda: page.plots.redraws > 5, timeout=10000)
    screenshot(window, f"connect-{protocol}")
    start_session(window, qtbot, segment="thigh")
    assert window.context.session.unit_id == said  # the id the unit gave
    motion = window.motion_page
    qtbot.waitUntil(lambda: motion.guidance is not None and motion.guidance.ready,
                    timeout=MOTION_TIMEOUT_MS)
    motion.stop_button.click()
    qtbot.waitUntil(lambda: window.stack.currentWidget() is window.results_page,
                    timeout=60000)
    results = window.results_page
    assert results.result.calibrations, "every method ran on the unit's recording"
    assert results.orientation.segment == "femur_l"  # the 3D view draws the thigh
    recording = load_recording(window.context.unit.last_recording)
    assert recording.meta["unit_id"] == said
    assert recording.meta["segment"] == "femur_l"
    assert recording.meta["model"] == window.context.unit.acquisition.device_info["model"]
    screenshot(window, f"results-{protocol}")


def test_a_set_of_mixed_units_exports_recordings_opensense_takes(make_set_window, qtbot,
                                                                 tmp_path, screenshot):
    """A lab unit, an MTi and a Shimmer3 on pelvis and thighs: guided, computed, exported;
    ``magcal posture <recordings> --profile set.json --format opensense`` places each one on
    OpenSim's body."""
    window = make_set_window(3)
    for row, protocol in enumerate(("binary-v1", "xsens-mtdata2", "shimmer3")):
        window.setup.table.cellWidget(row, 2).set_protocol(protocol)
    ids = [m.unit_id for m in window.setup.members()]
    assert ids[0] == "SIM-0001" and ids[1] != "SIM-0002"  # the emulated MTi's DeviceID
    connect(window, qtbot)
    assert [u.protocol for u in window.units] == ["binary-v1", "xsens-mtdata2", "shimmer3"]
    qtbot.waitUntil(lambda: all(u.acquisition.device_info.get("unit_id") for u in window.units),
                    timeout=CONNECT_TIMEOUT_MS)
    assert [u.said_id for u in window.units] == ["", "", ""], "each unit says its listed id"
    window.live.start_button.click()
    qtbot.waitUntil(lambda: all(ready(window, i) for i in range(3)),
                    timeout=SET_MOTION_TIMEOUT_MS)
    screenshot(window, "set-mixed-live")
    compute(window, qtbot)
    out = tmp_path / "set"
    doc = window.export(out)
    check_set(out, ids)
    assert [e["segment"] for e in doc["profiles"]] == ["pelvis", "femur_l", "femur_r"]
    recordings = [window.recording_folder / e["recording"] for e in doc["profiles"]]
    assert [load_recording(p).meta["segment"] for p in recordings] == [
        "pelvis", "femur_l", "femur_r"]
    sto = tmp_path / "trial.sto"
    done = subprocess.run([sys.executable, "-m", "magcal", "posture", *map(str, recordings),
                           "--profile", str(out / "set.json"), "--format", "opensense",
                           "-o", str(sto)], capture_output=True, text=True, cwd=REPO,
                          timeout=300)
    assert done.returncode == 0, done.stderr
    header = next(line for line in sto.read_text().splitlines() if line.startswith("time"))
    assert header.split("\t") == ["time", "pelvis_imu", "femur_l_imu", "femur_r_imu"]


def test_a_card_reconnects_its_unit_while_the_others_go_on(make_set_window, qtbot):
    window = make_set_window(3, protocol="xsens-mtdata2")
    connect(window, qtbot)
    window.units[1].options["unplug_after"] = 3.0  # from the start of the motion
    window.live.start_button.click()
    qtbot.waitUntil(lambda: window.units[1].state == "disconnected", timeout=CONNECT_TIMEOUT_MS)
    card = window.live.cards[1]
    qtbot.waitUntil(card.reconnect.isVisible, timeout=5000)
    assert not window.live.cards[0].reconnect.isVisible()
    others = [window.units[i].acquisition for i in (0, 2)]
    first_file = window.units[1].recording_path
    kept = load_recording(first_file)
    card.reconnect.click()
    assert window.units[1].state == "connecting"  # its port opens on a worker thread
    qtbot.waitUntil(lambda: window.units[1].state == "connected", timeout=CONNECT_TIMEOUT_MS)
    assert not card.reconnect.isVisible()
    assert [window.units[i].acquisition for i in (0, 2)] == others, "the others untouched"
    assert all(a.running for a in others)
    second_file = window.units[1].recording_path
    assert second_file != first_file and second_file.name.endswith("_2.csv")
    assert "connected again" in window.messages.text
    samples = window.units[1].stats().samples
    qtbot.waitUntil(lambda: window.units[1].stats().samples > samples + 50,
                    timeout=CONNECT_TIMEOUT_MS)
    qtbot.waitUntil(lambda: ready(window, 1), timeout=SET_MOTION_TIMEOUT_MS)
    assert len(load_recording(first_file)) == len(kept), "the first file is kept as it was"
    compute(window, qtbot)
    assert window.outcomes[1].recording == second_file
    assert not window.outcomes[1].cause, window.outcomes[1].cause


def test_a_unit_that_never_answers_its_handshake_is_named_and_blocks_nothing(make_window,
                                                                              qtbot):
    """An MTi whose receive line is cut (it neither answers nor streams): the reader thread
    gives up, the page says why in one message, the window stays responsive."""
    window = make_window(autoconnect=False,
                         unit_options={"device_options": {"answers": False,
                                                          "streaming": False}})
    page = window.connect_page
    page.select_simulated()
    page.protocol.set_protocol("xsens-mtdata2")
    page.toggle_connection()
    assert page.state.text() == "connecting"  # the GUI thread did not wait for the unit
    window.next_button.click()
    assert window.stack.currentWidget() is page and "answered" in window.messages.text
    qtbot.waitUntil(lambda: page.state.text() == "disconnected", timeout=CONNECT_TIMEOUT_MS)
    assert window.messages.level == "error"
    assert "MTi" in window.messages.text and "no answer" in window.messages.text
    assert not window.context.unit.is_connected
