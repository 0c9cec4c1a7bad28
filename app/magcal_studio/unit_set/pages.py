"""The set window's pages: units and segments, connect and move, compute, results."""

from __future__ import annotations

from PySide6.QtCore import QEvent, Qt, Signal
from PySide6.QtGui import QFont
from PySide6.QtWidgets import (
    QAbstractItemView,
    QComboBox,
    QFormLayout,
    QGridLayout,
    QHBoxLayout,
    QHeaderView,
    QLabel,
    QLineEdit,
    QProgressBar,
    QPushButton,
    QScrollArea,
    QStackedWidget,
    QTableWidget,
    QTableWidgetItem,
    QVBoxLayout,
    QWidget,
)
from serial.tools import list_ports

from magcal.unit_set import SetMember, UnitOutcome, default_members

from ..pages.connect import ProtocolField
from ..unit import SIMULATED
from ..widgets.badge import Badge
from ..widgets.segment_picture import SegmentField, segment_text
from ..widgets.theme import state_colour
from .body_map import BodyMap
from .cards import UnitCard
from .controller import simulated_unit_id

COLUMNS = ("unit id", "segment", "sensor unit", "port")
SEGMENT_COLUMN, PROTOCOL_COLUMN, PORT_COLUMN = 1, 2, 3
SUMMARY_COLUMNS = ("unit", "segment", "verdict", "residual (% of field)", "recommended method",
                   "remark")


def heading(text: str) -> QLabel:
    label = QLabel(text)
    font = QFont(label.font())
    font.setPointSizeF(font.pointSizeF() * 1.5)
    font.setBold(True)
    label.setFont(font)
    return label


def prompt(text: str = "") -> QLabel:
    label = QLabel(text, wordWrap=True, textInteractionFlags=Qt.TextSelectableByMouse)
    font = QFont(label.font())
    font.setPointSizeF(font.pointSizeF() * 1.2)
    label.setFont(font)
    return label


class SetupPage(QWidget):
    """Who is calibrated, and which unit sits on which segment (a table and a body map)."""

    connect_requested = Signal()

    def __init__(self, parent=None):
        super().__init__(parent)
        self.athlete = QLineEdit(placeholderText="e.g. A017")
        self.table = QTableWidget(0, len(COLUMNS))
        self.table.setHorizontalHeaderLabels(COLUMNS)
        self.table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        header = self.table.horizontalHeader()
        header.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        for column in (SEGMENT_COLUMN, PROTOCOL_COLUMN):  # share the width
            header.setSectionResizeMode(column, QHeaderView.ResizeMode.Stretch)
        self.table.horizontalHeaderItem(SEGMENT_COLUMN).setToolTip(
            "The segment by its OpenSim body name (written into the recordings)")
        self.table.verticalHeader().hide()
        self.body_map = BodyMap()
        self.body_map.segment_clicked.connect(self.assign_selected)
        self.table.itemSelectionChanged.connect(self.refresh_map)
        self.table.itemChanged.connect(self.refresh_map)
        add = QPushButton("&Add a unit")
        add.clicked.connect(lambda: self.add_member(None))
        remove = QPushButton("&Remove the unit")
        remove.clicked.connect(self.remove_selected)
        self.connect_button = QPushButton("&Connect all", default=True)
        self.connect_button.clicked.connect(self.connect_requested)
        form = QFormLayout()
        form.addRow("Athlete id", self.athlete)
        buttons = QHBoxLayout()
        for button in (add, remove):
            buttons.addWidget(button)
        buttons.addStretch(1)
        buttons.addWidget(self.connect_button)
        left = QVBoxLayout()
        left.addLayout(form)
        left.addWidget(self.table, 1)
        left.addLayout(buttons)
        row = QHBoxLayout()
        row.addLayout(left, 2)
        row.addWidget(self.body_map, 1)
        layout = QVBoxLayout(self)
        layout.addWidget(heading("Units and segments"))
        layout.addWidget(prompt("List the units strapped on the athlete: select a unit, then "
                                "click its segment on the body map (or choose it in the "
                                "table). Then connect all."))
        layout.addLayout(row, 1)

    # -- the table ----------------------------------------------------------------------------
    def set_members(self, members: list[SetMember]) -> None:
        self.table.setRowCount(0)
        for member in members:
            self.add_member(member)
        self.table.selectRow(0)

    def add_member(self, member: SetMember | None, protocol: str = "") -> None:
        """A row for ``member`` (None: a simulated unit on a free segment), speaking
        ``protocol`` (default: the row above's)."""
        row = self.table.rowCount()
        protocol = protocol or (self.protocols()[-1] if row else "")
        if member is None:
            taken = {m.segment_label for m in self.members()}
            spare = [m for m in default_members(15) if m.segment_label not in taken]
            member = SetMember(simulated_unit_id(protocol or "binary-v1", row + 1), *(
                (spare[0].segment, spare[0].side) if spare else ("trunk", "")), SIMULATED)
        self.table.insertRow(row)
        self.table.setItem(row, 0, QTableWidgetItem(member.unit_id))
        segment = SegmentField()
        segment.set_segment(member.segment, member.side)
        unit = ProtocolField()
        unit.set_protocol(protocol)
        unit.currentIndexChanged.connect(lambda _i, u=unit: self._protocol_changed(u))
        unit.previous = unit.protocol()
        port = QComboBox(editable=True)
        port.addItem("simulated", SIMULATED)
        for found in list_ports.comports():
            port.addItem(found.device, found.device)
        port.setCurrentText("simulated" if member.port in ("", SIMULATED) else member.port)
        segment.currentIndexChanged.connect(self.refresh_map)
        for column, widget in ((SEGMENT_COLUMN, segment), (PROTOCOL_COLUMN, unit),
                               (PORT_COLUMN, port)):
            self.table.setCellWidget(row, column, widget)
        self.table.selectRow(row)
        self.refresh_map()

    def remove_selected(self) -> None:
        row = self.table.currentRow()
        if row >= 0:
            self.table.removeRow(row)
            self.refresh_map()

    def members(self) -> list[SetMember]:
        members = []
        for row in range(self.table.rowCount()):
            item = self.table.item(row, 0)
            segment, port = (self.table.cellWidget(row, c) for c in (SEGMENT_COLUMN, PORT_COLUMN))
            if item is None or segment is None:
                continue
            port_text = port.currentText().strip()
            members.append(SetMember(item.text().strip() or f"unit-{row + 1}",
                                     *segment.segment_and_side(),
                                     SIMULATED if port_text in ("simulated", "") else port_text))
        return members

    def protocols(self) -> list[str]:
        """Each listed unit's protocol, in the order of :meth:`members`."""
        return [self.table.cellWidget(row, PROTOCOL_COLUMN).protocol()
                for row in range(self.table.rowCount())
                if self.table.item(row, 0) is not None
                and self.table.cellWidget(row, SEGMENT_COLUMN) is not None]

    def _protocol_changed(self, field: ProtocolField) -> None:
        """A simulated unit's listed id follows the id the new kind of simulated unit gives
        (an emulated MTi says its DeviceID), unless the operator typed another one."""
        row = next(r for r in range(self.table.rowCount())
                   if self.table.cellWidget(r, PROTOCOL_COLUMN) is field)
        item, port = self.table.item(row, 0), self.table.cellWidget(row, PORT_COLUMN)
        simulated = port is not None and port.currentText() in ("simulated", "")
        if item and simulated and item.text() == simulated_unit_id(field.previous, row + 1):
            item.setText(simulated_unit_id(field.protocol(), row + 1))
        field.previous = field.protocol()

    def set_protocol(self, protocol: str) -> None:
        """Every listed unit speaks ``protocol`` (``--units N`` of one kind)."""
        for row in range(self.table.rowCount()):
            self.table.cellWidget(row, PROTOCOL_COLUMN).set_protocol(protocol)

    def assign_selected(self, segment: str, side: str) -> None:
        """A click on the body map: the selected unit goes to that segment."""
        row = self.table.currentRow()
        if row < 0:
            return
        self.table.cellWidget(row, SEGMENT_COLUMN).set_segment(segment, side)
        self.refresh_map()

    def refresh_map(self) -> None:
        members = self.members()
        marks: dict[tuple[str, str], tuple[str, str]] = {}
        for member in members:
            key = (member.segment, member.side)
            ids = f"{marks[key][0]}, {member.unit_id}" if key in marks else member.unit_id
            marks[key] = (ids, "fail" if key in marks else "idle")  # two on one: a slip
        row = self.table.currentRow()
        current = (members[row].segment, members[row].side) if 0 <= row < len(members) else None
        self.body_map.set_marks(marks, current)


class LivePage(QWidget):
    """Connected units: one status card each, and what the operator asks for next. The
    cards share the page's height (their traces grow), beside the body map."""

    reconnect_requested = Signal(int)  # a card's unit index

    def __init__(self, parent=None):
        super().__init__(parent)
        self.instruction = QLabel(wordWrap=True)
        font = QFont(self.instruction.font())
        font.setPointSizeF(font.pointSizeF() * 1.35)
        font.setBold(True)
        self.instruction.setFont(font)
        self.summary = Badge("0 of 0 units ready", widest="00 of 00 units ready, 00 "
                             "disconnected")
        self.waiting = QLabel(wordWrap=True)
        self.start_button = QPushButton("&Start the motion (record all)", default=True)
        self.stop_button = QPushButton("Stop and &compute all")
        self.back_button = QPushButton("< Disconnect all")
        self.body_map = BodyMap()
        self.body_map.setToolTip("Green: enough motion; orange: recording, keep moving; red: "
                                 "disconnected")
        self.body_map.setMinimumSize(150, 260)
        self.cards: list[UnitCard] = []
        self.max_columns = self.columns = 0
        self.grid = QGridLayout()
        self.grid.setSpacing(6)
        holder = QWidget()
        holder_layout = QVBoxLayout(holder)
        holder_layout.setContentsMargins(0, 0, 0, 0)
        holder_layout.addLayout(self.grid)
        self.scroll = QScrollArea(widgetResizable=True)
        self.scroll.setWidget(holder)
        self.scroll.setHorizontalScrollBarPolicy(Qt.ScrollBarPolicy.ScrollBarAlwaysOff)
        self.scroll.viewport().installEventFilter(self)
        status = QHBoxLayout()
        for widget in (self.back_button, self.summary):
            status.addWidget(widget)
        status.addStretch(1)
        status.addWidget(self.start_button)
        status.addWidget(self.stop_button)
        left = QVBoxLayout()
        left.addWidget(self.body_map, 1)
        left.addWidget(self.waiting)
        row = QHBoxLayout()
        row.addLayout(left, 1)
        row.addWidget(self.scroll, 5)
        layout = QVBoxLayout(self)
        layout.addWidget(heading("Connect and move"))
        layout.addWidget(self.instruction)
        layout.addLayout(status)
        layout.addLayout(row, 1)

    def set_cards(self, titles: list[str], columns: int) -> None:
        """One card per unit, at most ``columns`` a row (fewer when they would not fit)."""
        for card in self.cards:
            self.grid.removeWidget(card)
            card.deleteLater()
        self.cards = [UnitCard(title) for title in titles]
        for index, card in enumerate(self.cards):
            card.reconnect_requested.connect(lambda i=index: self.reconnect_requested.emit(i))
        self.max_columns, self.columns = columns, 0
        self._arrange()

    def _arrange(self) -> None:
        if not self.cards:
            return
        card_width = self.cards[0].minimumSizeHint().width() + self.grid.spacing()
        room = self.scroll.viewport().width()
        columns = max(1, min(self.max_columns,  # the last column needs no spacing
                             (room + self.grid.spacing()) // max(1, card_width)))
        if columns == self.columns:
            return
        self.columns = columns
        for card in self.cards:
            self.grid.removeWidget(card)
        for index, card in enumerate(self.cards):
            self.grid.addWidget(card, index // columns, index % columns)
        for column in range(self.max_columns):
            self.grid.setColumnStretch(column, 1 if column < columns else 0)

    def eventFilter(self, watched, event) -> bool:
        if watched is self.scroll.viewport() and event.type() == QEvent.Type.Resize:
            self._arrange()  # the room the cards have changed
        return False


class ComputePage(QWidget):
    """Every unit computed on the worker pool, one progress bar each."""

    def __init__(self, parent=None):
        super().__init__(parent)
        self.status = prompt()
        self.grid = QGridLayout()
        self.bars: list[QProgressBar] = []
        self.texts: list[QLabel] = []
        self.cancel_button = QPushButton("Cancel")
        holder = QWidget()
        holder_layout = QVBoxLayout(holder)
        holder_layout.addLayout(self.grid)
        holder_layout.addStretch(1)
        scroll = QScrollArea(widgetResizable=True)
        scroll.setWidget(holder)
        layout = QVBoxLayout(self)
        layout.addWidget(heading("Compute all"))
        layout.addWidget(self.status)
        layout.addWidget(scroll, 1)
        buttons = QHBoxLayout()
        buttons.addWidget(self.cancel_button)
        buttons.addStretch(1)
        layout.addLayout(buttons)

    def set_units(self, labels: list[str]) -> None:
        while self.grid.count():
            widget = self.grid.takeAt(0).widget()
            if widget:
                widget.deleteLater()
        self.bars, self.texts = [], []
        for row, label in enumerate(labels):
            bar, text = QProgressBar(maximum=100), QLabel(wordWrap=True)
            self.grid.addWidget(QLabel(label), row, 0)
            self.grid.addWidget(bar, row, 1)
            self.grid.addWidget(text, row, 2)
            self.bars.append(bar)
            self.texts.append(text)
        self.grid.setColumnStretch(1, 1)
        self.grid.setColumnStretch(2, 2)


class SummaryPage(QWidget):
    """All units at a glance; a row opens that unit's results (:attr:`drill_down`)."""

    drill_down = Signal(int)

    def __init__(self, parent=None):
        super().__init__(parent)
        self.status = prompt()
        self.table = QTableWidget(0, len(SUMMARY_COLUMNS), alternatingRowColors=True)
        self.table.setHorizontalHeaderLabels(SUMMARY_COLUMNS)
        self.table.setEditTriggers(QTableWidget.EditTrigger.NoEditTriggers)
        self.table.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.table.setWordWrap(True)
        self.table.verticalHeader().hide()
        header = self.table.horizontalHeader()
        header.setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        header.setSectionResizeMode(len(SUMMARY_COLUMNS) - 1, QHeaderView.ResizeMode.Stretch)
        header.sectionResized.connect(lambda *_: self.table.resizeRowsToContents())
        self.table.cellDoubleClicked.connect(lambda row, _column: self.drill_down.emit(row))
        self.details_button = QPushButton("Unit &details...")
        self.details_button.clicked.connect(
            lambda: self.table.currentRow() >= 0 and self.drill_down.emit(self.table.currentRow()))
        self.library_button = QPushButton("Export the set to the &library")
        self.folder_button = QPushButton("Export the set to a &folder...")
        self.report_button = QPushButton("Set &report (PDF)...")
        self.new_button = QPushButton("&New set")
        self.saved = QLabel(wordWrap=True, textInteractionFlags=Qt.TextSelectableByMouse)
        buttons = QHBoxLayout()
        for button in (self.details_button, self.library_button, self.folder_button,
                       self.report_button):
            buttons.addWidget(button)
        buttons.addStretch(1)
        buttons.addWidget(self.new_button)
        layout = QVBoxLayout(self)
        layout.addWidget(heading("Results of the set"))
        layout.addWidget(self.status)
        layout.addWidget(self.table, 1)
        layout.addLayout(buttons)
        layout.addWidget(self.saved)

    def showEvent(self, event) -> None:
        super().showEvent(event)
        self.table.resizeRowsToContents()  # the wrapped remarks at the width they have now

    def show_outcomes(self, outcomes: list[UnitOutcome]) -> None:
        self.table.setRowCount(len(outcomes))
        for row, outcome in enumerate(outcomes):
            residual = outcome.residual_percent
            method = outcome.shown_result.info.label if outcome.method else "-"
            remark = outcome.cause or _why(outcome)
            member = outcome.member
            values = (member.unit_id, segment_text(member.segment, member.side), outcome.verdict,
                      "-" if residual is None else f"{residual:.2f}", method, remark)
            for column, value in enumerate(values):
                item = QTableWidgetItem(value)
                item.setToolTip(value)
                if column == 3:
                    item.setTextAlignment(Qt.AlignmentFlag.AlignRight
                                          | Qt.AlignmentFlag.AlignVCenter)
                if column == 2:
                    item.setForeground(state_colour("fail" if value == "refused" else value))
                self.table.setItem(row, column, item)
        self.table.resizeRowsToContents()
        good = sum(1 for o in outcomes if not o.cause)
        self.status.setText(f"{good} of {len(outcomes)} units have a profile to export. "
                            "Double-click a unit for its Table 1, quality checks and posture.")


def _why(outcome: UnitOutcome) -> str:
    """The recommendation's reason without the method and verdict the row already shows."""
    reason = outcome.session.recommendation().reason
    head = f"{outcome.shown_result.info.label}: verdict {outcome.verdict}, "
    return reason[len(head):] if reason.startswith(head) else reason


class DrillDown(QWidget):
    """One unit's results: the single-unit wizard's results page, with a way back."""

    back = Signal()

    def __init__(self, results_page, parent=None):
        super().__init__(parent)
        self.results = results_page
        self.title = heading("")
        back = QPushButton("< Back to the set")
        back.clicked.connect(self.back)
        top = QHBoxLayout()
        top.addWidget(back)
        top.addWidget(self.title, 1)
        layout = QVBoxLayout(self)
        layout.addLayout(top)
        layout.addWidget(results_page, 1)


class ResultsStack(QStackedWidget):
    def __init__(self, summary: SummaryPage, drill: DrillDown, parent=None):
        super().__init__(parent)
        self.summary, self.drill = summary, drill
        self.addWidget(summary)
        self.addWidget(drill)
        drill.back.connect(lambda: self.setCurrentWidget(summary))
