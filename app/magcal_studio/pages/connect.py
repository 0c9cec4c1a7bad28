"""Step 1: choose and connect the sensor unit; live plots with rate and error badges."""

from __future__ import annotations

from PySide6.QtCore import QTimer
from PySide6.QtWidgets import QComboBox, QFormLayout, QHBoxLayout, QLabel, QPushButton, QToolButton
from serial.tools import list_ports

from magcal.device import PROTOCOLS
from magcal.errors import InputError
from magcal.sensors import DEFAULT_SENSOR, available_sensors, load_sensor

from .. import settings
from ..unit import SIMULATED
from ..widgets.badge import Badge
from ..widgets.live_plots import LivePlots
from .base import Page

SIMULATED_LABEL = "Simulated sensor unit (built in)"
STATS_MS = 250


class ConnectPage(Page):
    title = "Connect the sensor unit"

    def __init__(self, context, parent=None):
        super().__init__(context, parent)
        self.port = QComboBox(editable=True, toolTip="A port found on this computer, the "
                              "simulated unit, or type any device path or pyserial URL")
        self.port.lineEdit().setPlaceholderText("/dev/ttyUSB0, COM3, socket://host:port ...")
        rescan = QToolButton(text="Rescan", toolTip="Look for serial ports again")
        rescan.clicked.connect(self.scan_ports)
        self.protocol = QComboBox()
        self.protocol.addItems(PROTOCOLS)
        self.sensor = QComboBox()
        self.sensor.addItems(available_sensors())
        self.sensor.setCurrentText(DEFAULT_SENSOR)
        self.sensor.currentTextChanged.connect(self._sensor_chosen)
        self.connect_button = QPushButton("&Connect", default=True)
        self.connect_button.clicked.connect(self.toggle_connection)
        self.state = Badge("disconnected", widest="not connected")
        self.rate = Badge("rate -", widest="0000 Hz")
        self.errors = Badge("errors 0", widest="errors 00000")
        self.samples = Badge("samples 0", widest="samples 00000000")
        port_row = QHBoxLayout()
        port_row.addWidget(self.port, 1)
        port_row.addWidget(rescan)
        form = QFormLayout()
        form.addRow("Port", port_row)
        form.addRow("Protocol", self.protocol)
        form.addRow("Sensor description", self.sensor)
        badges = QHBoxLayout()
        for widget in (self.connect_button, self.state, self.samples, self.rate, self.errors):
            badges.addWidget(widget)
        self.plots = LivePlots(context.unit.latest)
        badges.addStretch(1)
        badges.addWidget(QLabel("Plot the last"))
        badges.addWidget(self.plots.window)
        self.body.addLayout(form)
        self.body.addLayout(badges)
        self.body.addWidget(self.plots, 1)
        self._stats_timer = QTimer(self, interval=STATS_MS, timeout=self.show_stats)
        self._stats_timer.start()
        unit = context.unit
        unit.connected.connect(self._on_connected)
        unit.disconnected.connect(self._on_disconnected)
        unit.stopped.connect(self._on_stopped)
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
        self.protocol.setCurrentText(load_sensor(sensor_id).protocol)

    # -- connection ---------------------------------------------------------------------------
    def toggle_connection(self) -> None:
        if self.context.unit.is_connected:
            self.context.unit.disconnect_unit()
            self.state.set("disconnected")
            self.connect_button.setText("&Connect")
            return
        port = self.selected_port()
        if not port:
            self.context.messages.show_message("no port chosen: pick one, type a device path, "
                                               "or choose the simulated unit", "warn")
            return
        try:
            self.context.unit.connect_unit(port, self.protocol.currentText(),
                                           load_sensor(self.sensor.currentText()))
        except InputError as exc:
            self.state.set("not connected", "error")
            self.context.messages.show_message(str(exc), "error")
            return
        settings.remember_port(port)

    def _on_connected(self, message: str) -> None:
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
        return "" if self.context.unit.is_connected else "connect a sensor unit first"
