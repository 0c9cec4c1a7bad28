"""A port whose open blocks (a Bluetooth rfcomm port can take seconds) never freezes the
window: the main window's Connect, the set window's Connect all and a card's Reconnect open
their ports on worker threads; the page then shows the unit connected, or the one-line error
(issue 19 follow-up: device I/O never on the GUI thread)."""

from __future__ import annotations

import threading

import pytest
import serial
from PySide6.QtCore import QTimer

import magcal.device.acquisition as acquisition
from magcal.errors import InputError
from magcal.unit_set import SetMember

from .test_unit_set import CONNECT_TIMEOUT_MS

pytestmark = pytest.mark.gui
TICKS = 5          # timer ticks the GUI must deliver while the port is still opening
BLOCK_LIMIT_S = 20  # a port that would block the GUI thread gives up after this
SLOW_PORT = "/dev/rfcomm0"


class SlowPorts:
    """``open_port`` replaced by one that blocks until the GUI's timer has fired TICKS times
    (it never does while the GUI thread itself is blocked: then it gives up after
    BLOCK_LIMIT_S); records how many ticks the GUI delivered while each open blocked."""

    def __init__(self, monkeypatch, fail: bool = False):
        self.fail, self.ticks, self.seen = fail, 0, []
        self.original = acquisition.open_port
        self.released = threading.Event()
        self.timer = QTimer(interval=10, timeout=self._tick)
        self.timer.start()
        monkeypatch.setattr(acquisition, "open_port", self._open)

    def _tick(self) -> None:
        self.ticks += 1
        if self.ticks >= TICKS:
            self.released.set()

    def _open(self, port: str, baudrate: int = 115200):
        if not port.startswith(SLOW_PORT):  # a simulated unit's pty
            return self.original(port, baudrate)
        start = self.ticks
        self.released.clear()
        self.released.wait(BLOCK_LIMIT_S)
        self.seen.append(self.ticks - start)
        if self.fail:
            raise InputError(f"cannot open port {port} (Host is down): check the device path")
        return serial.serial_for_url("loop://", baudrate=baudrate,
                                     timeout=acquisition.READ_TIMEOUT_S)



def _connect_slowly(make_window, protocol: str = "csv"):
    """A window whose connect page starts connecting to the slow port."""
    window = make_window(autoconnect=False)
    page = window.connect_page
    page.port.setEditText(SLOW_PORT)
    page.protocol.set_protocol(protocol)
    page.toggle_connection()
    return window, page


def test_connect_keeps_the_window_running_while_the_port_opens(make_window, qtbot, monkeypatch):
    slow = SlowPorts(monkeypatch)
    window, page = _connect_slowly(make_window)
    assert page.state.text() == "connecting"
    qtbot.waitUntil(lambda: page.state.text() == "connected", timeout=CONNECT_TIMEOUT_MS)
    assert slow.seen and slow.seen[0] >= TICKS, "the GUI froze while the port opened"
    assert window.context.unit.is_connected
    page.toggle_connection()
    assert not window.context.unit.is_connected


def test_a_port_that_fails_slowly_shows_the_one_line_error(make_window, qtbot, monkeypatch):
    slow = SlowPorts(monkeypatch, fail=True)
    window = make_window(autoconnect=False)
    page = window.connect_page
    page.port.setEditText(SLOW_PORT)
    page.toggle_connection()
    qtbot.waitUntil(lambda: page.state.text() == "not connected", timeout=CONNECT_TIMEOUT_MS)
    assert slow.seen[0] >= TICKS
    assert window.messages.level == "error"
    assert window.messages.text.startswith(f"cannot open port {SLOW_PORT} (Host is down)")
    assert "\n" not in window.messages.text
    assert page.connect_button.text() == "&Connect" and not window.context.unit.is_connected


def test_disconnecting_while_the_port_opens_leaves_nothing_running(make_window, qtbot,
                                                                   monkeypatch):
    slow = SlowPorts(monkeypatch)
    window, page = _connect_slowly(make_window)
    page.toggle_connection()  # given up before the port opened
    assert page.state.text() == "disconnected"
    qtbot.waitUntil(lambda: bool(slow.seen), timeout=CONNECT_TIMEOUT_MS)
    qtbot.waitUntil(lambda: window.context.jobs.pool.activeThreadCount() == 0,
                    timeout=CONNECT_TIMEOUT_MS)
    qtbot.wait(100)  # the queued result, if any, is handled
    assert not window.context.unit.is_connected and page.state.text() == "disconnected"


def test_the_set_connects_and_reconnects_without_freezing(make_set_window, qtbot, monkeypatch):
    """Connect all: the slow Bluetooth unit fails in one line, the simulated one streams, the
    window runs meanwhile; the failed card's Reconnect then opens the port (slowly again)."""
    slow = SlowPorts(monkeypatch, fail=True)
    members = [SetMember("U1", "thigh", "left", "simulated"),
               SetMember("U2", "shank", "left", SLOW_PORT)]
    window = make_set_window(members=members)
    window.setup.athlete.setText("A017")
    window.setup.connect_button.click()
    assert window.stack.currentWidget() is window.live
    assert window.units[1].state == "connecting"
    qtbot.waitUntil(lambda: window.units[1].state == "error", timeout=CONNECT_TIMEOUT_MS)
    assert slow.seen[0] >= TICKS, "the GUI froze while the port opened"
    assert window.messages.level == "error"
    assert window.messages.text.startswith(f"U2: cannot open port {SLOW_PORT} (Host is down)")
    assert window.live.cards[1].reconnect.isVisible()
    qtbot.waitUntil(lambda: window.units[0].stats().samples > 50, timeout=CONNECT_TIMEOUT_MS)
    slow.fail = False
    slow.ticks = 0
    window.live.cards[1].reconnect.click()
    assert window.units[1].state == "connecting"
    qtbot.waitUntil(lambda: window.units[1].connected, timeout=CONNECT_TIMEOUT_MS)
    assert slow.seen[1] >= TICKS
    assert window.units[0].connected, "the other unit went on"
    assert "U2 connected again" in window.messages.text
