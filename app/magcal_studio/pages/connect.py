"""Step 1: choose and connect the sensor unit; live plots with rate and error badges.

One flow for any unit: the port, then the unit by its device name (the baud rate where it
matters), or "Detect", which asks the unit on the chosen port (that port only, on a worker
thread) which protocol it speaks and picks it. The simulated unit emulates any of them (an
MTi answers its handshake as the device does). Connecting returns at once: a worker thread
opens the port (a Bluetooth port can take seconds), the reader thread asks a unit with a
handshake, and the state badge says "connecting" until the unit streams or answered."""

from __future__ import annotations

from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QComboBox, QFormLayout, QHBoxLayout, QLabel, QPushButton, QToolButton
from serial.tools import list_ports

from magcal.device import sensor_for_protocol
from magcal.sensors import DEFAULT_SENSOR, available_sensors, load_sensor

from .. import settings, tasks
from ..unit import SIMULATED, protocol_choices
from ..widgets.badge import Badge
from ..widgets.live_plots import LivePlots
from .base import Page

SIMULATED_LABEL = "Simulated sensor unit (built in)"
STATS_MS = 250


class ProtocolField(QComboBox):
    """The unit's protocol, listed by device name; :meth:`protocol` is the protocol's id."""

    def __init__(self, parent=None):
        super().__init__(parent)
        for protocol, text in protocol_choices():
            self.addItem(text, protocol)
        self.setSizeAdjustPolicy(QComboBox.SizeAdjustPolicy.AdjustToMinimumContentsLengthWithIcon)
        self.setMinimumContentsLength(24)  # a table cell elides the longest names; the list not
        hint = "What the unit speaks: its maker's protocol (or Detect finds it)"
        # the whole name first: a table cell elides it
        self.currentTextChanged.connect(lambda name: self.setToolTip(f"{name}\n{hint}"))
        self.setToolTip(f"{self.currentText()}\n{hint}")

    def protocol(self) -> str:
        return self.currentData()

    def set_protocol(self, protocol: str) -> None:
        index = self.findData(protocol)
        if index >= 0:
            self.setCurrentIndex(index)


class ConnectPage(Page):
    title = "Connect the sensor unit"

    def __init__(self, context, parent=None):
        super().__init__(context, parent)
        self.port = QComboBox(editable=True, toolTip="A port found on this computer, the "
                              "simulated unit, or type any device path or pyserial URL")
        self.port.lineEdit().setPlaceholderText("/dev/ttyUSB0, COM3, socket://host:port ...")
        rescan = QToolButton(text="Rescan", toolTip="Look for serial ports again")
        rescan.clicked.connect(self.scan_ports)
        self.detect_button = QToolButton(text="Detect", toolTip="Ask the unit on this port "
                                         "which protocol it speaks (no other port is touched)")
        self.detect_button.clicked.connect(self.detect)
        self._detect_job = None
        self.protocol = ProtocolField()
        self.protocol.currentIndexChanged.connect(self._protocol_chosen)
        self.sensor = QComboBox()
        self.sensor.addItems(available_sensors())
        self.sensor.setCurrentText(DEFAULT_SENSOR)
        self.sensor.currentTextChanged.connect(self._sensor_chosen)
        self.connect_button = QPushButton("&Connect", default=True)
        self.connect_button.clicked.connect(self.toggle_connection)
        self.state = Badge("disconnected", widest="not connected")
        self.found = QLabel(wordWrap=True)  # what Detect found, what the handshake said
        self.rate = Badge("rate -", widest="0000 Hz")
        self.errors = Badge("errors 0", widest="errors 00000")
        self.samples = Badge("samples 0", widest="samples 00000000")
        port_row = QHBoxLayout()
        port_row.addWidget(self.port, 1)
        port_row.addWidget(rescan)
        port_row.addWidget(self.detect_button)
        form = QFormLayout()
        form.addRow("Port", port_row)
        form.addRow("Sensor unit", self.protocol)
        form.addRow("Sensor description", self.sensor)
        badges = QHBoxLayout()
        for widget in (self.connect_button, self.state, self.samples, self.rate, self.errors):
            badges.addWidget(widget)
        self.plots = LivePlots(context.unit.latest)
        badges.addStretch(1)
        badges.addWidget(QLabel("Plot the last"))
        badges.addWidget(self.plots.window)
        self.body.addLayout(form)
        self.body.addWidget(self.found)
        self.body.addLayout(badges)
        self.body.addWidget(self.plots, 1)
        self._stats_timer = QTimer(self, interval=STATS_MS, timeout=self.show_stats)
        self._stats_timer.start()
        unit = context.unit
        unit.connected.connect(self._on_connected)
        unit.disconnected.connect(self._on_disconnected)
        unit.open_failed.connect(self._on_open_failed)
        unit.stopped.connect(self._on_stopped)
        unit.handshake.connect(self.found.setText)
        self._sensor_chosen(self.sensor.currentText())
        self.scan_ports()

    # -- ports --------------------------------------------------------------------------------
    def scan_ports(self) -> None:
        """Ports found, then the simulated unit; the simulated unit is chosen unless a port
        is plugged in (or the last port used is here again)."""
        found = [(p.device, f"{p.device} - {p.description}") for p in list_ports.comports()]
        self.port.clear()
        for device, label in found:
            self.port.addItem(label, device)
        self.port.addItem(SIMULATED_LABEL, SIMULATED)
        last = settings.last_port()
        devices = [d for d, _ in found]
        if last in devices:
            self.port.setCurrentIndex(devices.index(last))
        elif not found or last == SIMULATED:
            self.port.setCurrentIndex(self.port.count() - 1)

    def selected_port(self) -> str:
        index = self.port.currentIndex()
        if index >= 0 and self.port.itemText(index) == self.port.currentText():
            return self.port.itemData(index)
        return self.port.currentText().strip()

    def select_simulated(self) -> None:
        self.port.setCurrentIndex(self.port.findData(SIMULATED))

    def _sensor_chosen(self, sensor_id: str) -> None:
        self.protocol.set_protocol(load_sensor(sensor_id).protocol)

    def _protocol_chosen(self) -> None:
        """The sensor description follows the unit chosen (when it was another unit's)."""
        protocol = self.protocol.protocol()
        if load_sensor(self.sensor.currentText()).protocol != protocol:
            self.sensor.setCurrentText(sensor_for_protocol(protocol).id)

    # -- detection ----------------------------------------------------------------------------
    def detect(self) -> None:
        """Ask the unit on the chosen port, on a worker thread; the answer picks the unit."""
        port = self.selected_port()
        problem = ("the simulated unit speaks whichever unit you choose: pick one in the list"
                   if port == SIMULATED else
                   "no port chosen: pick one, or type a device path" if not port else
                   "the unit is connected on this port: disconnect it first"
                   if (self.context.unit.is_connected or self.context.unit.is_connecting)
                   and self.context.unit.port == port else "")
        if problem:
            self.context.messages.show_message(problem, "warn")
            return
        self.detect_button.setEnabled(False)
        self.found.setText(f"Asking the unit on {port}...")
        self._detect_job = self.context.jobs.start(
            tasks.detect_unit, port,
            on={"finished": self._detected,
                "failed": lambda message: self._detect_failed(message),
                "done": self._detect_done})

    def _detected(self, detection) -> None:
        self.found.setText(detection.message)
        if detection.protocol:
            self.protocol.set_protocol(detection.protocol)
            self.context.messages.hide()
        else:
            self.context.messages.show_message(detection.message, "warn")

    def _detect_failed(self, message: str) -> None:
        self.found.setText("")
        self.context.messages.show_message(message, "error")

    def _detect_done(self) -> None:
        self._detect_job = None
        self.detect_button.setEnabled(True)

    @property
    def detecting(self) -> bool:
        return self._detect_job is not None

    # -- connection ---------------------------------------------------------------------------
    def toggle_connection(self) -> None:
        unit = self.context.unit
        if unit.is_connected or unit.is_connecting:
            unit.disconnect_unit()
            self.state.set("disconnected")
            self.connect_button.setText("&Connect")
            return
        port = self.selected_port()
        if not port:
            self.context.messages.show_message("no port chosen: pick one, type a device path, "
                                               "or choose the simulated unit", "warn")
            return
        unit.connect_unit(port, self.protocol.protocol(), load_sensor(self.sensor.currentText()))
        # the port opens on a worker thread; then the unit answers (its handshake)
        self.state.set("connecting", "warn")
        self.connect_button.setText("&Disconnect")
        settings.remember_port(port)

    def _on_open_failed(self, message: str) -> None:
        self.state.set("not connected", "error")
        self.connect_button.setText("&Connect")
        self.context.messages.show_message(message, "error")

    def _on_connected(self, message: str) -> None:
        self.found.setText(message)  # what the unit said about itself (id, model, rate)
        self.state.set("connected", "ok")
        self.connect_button.setText("&Disconnect")
        self.context.messages.hide()

    def _on_disconnected(self, message: str) -> None:
        self.state.set("disconnected", "error")
        self.connect_button.setText("&Connect")
        self.context.messages.show_message(message, "error")

    def _on_stopped(self) -> None:
        if not self.context.unit.is_connected:
            self.state.set("disconnected")
            self.connect_button.setText("&Connect")

    def show_stats(self) -> None:
        stats = self.context.unit.stats()
        self.samples.set(f"samples {stats.samples}", "ok" if stats.samples else "idle")
        expected = self.context.unit.arrival_rate_hz
        rate_ok = expected and abs(stats.rate_hz - expected) < 0.1 * expected
        self.rate.set(f"{stats.rate_hz:.0f} Hz", "ok" if rate_ok else
                      "warn" if stats.samples else "idle")
        errors = stats.crc_errors + stats.malformed + stats.dropped + stats.overruns
        self.errors.set(f"errors {errors}", "warn" if errors else "idle")
        self.errors.setToolTip(f"CRC errors {stats.crc_errors}, malformed {stats.malformed}, "
                               f"dropped (sequence gaps) {stats.dropped}, buffer overruns "
                               f"{stats.overruns}")

    def ready_to_leave(self) -> str:
        if self.context.unit.is_connecting:
            return "wait until the unit answered"
        if not self.context.unit.is_connected:
            return "connect a sensor unit first"
        return "" if self.context.unit.stats().samples else "wait until the unit answered"
