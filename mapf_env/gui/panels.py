"""The right and bottom panes: the robot table and the live charts.

:class:`RobotTableModel` shows :meth:`Session.table_rows` (id, position, start, current goal,
checkpoints visited, step, last action, heuristic, bucket); :class:`RobotTable` sorts by any column and maps its selection back
to robot ids. :class:`ChartsPanel` draws, with matplotlib's Qt backend, the thesis's two charts —
planner runtime and sum of costs over the steps, one line per run, points marked — and a third
tab with the node counts (generated/expanded, high/low level) the thesis named as future work.
"""

from __future__ import annotations

from typing import Any

import numpy as np
from matplotlib.backends.backend_qtagg import FigureCanvasQTAgg
from matplotlib.figure import Figure
from matplotlib.ticker import MaxNLocator
from PySide6.QtCore import (
    QAbstractTableModel,
    QItemSelectionModel,
    QModelIndex,
    QPersistentModelIndex,
    QSortFilterProxyModel,
    Qt,
    Signal,
)
from PySide6.QtWidgets import (
    QAbstractItemView,
    QComboBox,
    QHeaderView,
    QTableView,
    QTabWidget,
    QVBoxLayout,
    QWidget,
)

from mapf_env.evaluation.plots import line_style
from mapf_env.gui.session import CHART_METRICS, TABLE_COLUMNS, RobotRow, RunSeries

_NUMERIC = {0, 5, 7, 8}  # columns sorted as numbers (id, step, heuristic, bucket)
_CHECKPOINTS = 4


class RobotTableModel(QAbstractTableModel):
    """Rows of :class:`RobotRow`; replaced wholesale when the displayed step changes."""

    def __init__(self, parent=None) -> None:
        super().__init__(parent)
        self._rows: list[RobotRow] = []
        self._cells: list[tuple[str, ...]] = []

    def set_rows(self, rows: list[RobotRow]) -> None:
        if len(rows) != len(self._rows):
            self.beginResetModel()
            self._rows, self._cells = rows, [r.cells() for r in rows]
            self.endResetModel()
            return
        self._rows, self._cells = rows, [r.cells() for r in rows]
        if rows:
            self.dataChanged.emit(self.index(0, 0), self.index(len(rows) - 1, len(TABLE_COLUMNS) - 1))

    def row_data(self, row: int) -> RobotRow:
        return self._rows[row]

    def rowCount(self, parent=QModelIndex()) -> int:  # noqa: N802, B008 - Qt's signature
        return 0 if parent.isValid() else len(self._rows)

    def columnCount(self, parent=QModelIndex()) -> int:  # noqa: N802, B008
        return 0 if parent.isValid() else len(TABLE_COLUMNS)

    def data(self, index: QModelIndex | QPersistentModelIndex,  # noqa: N802
             role: int = Qt.ItemDataRole.DisplayRole) -> Any:
        if not index.isValid():
            return None
        if role == Qt.ItemDataRole.DisplayRole:
            return self._cells[index.row()][index.column()]
        if role == Qt.ItemDataRole.UserRole:  # sort key
            row = self._rows[index.row()]
            col = index.column()
            if col in _NUMERIC:
                return float(row.cells()[col])
            if col in (1, 2, 3):
                return tuple((row.position, row.start, row.goal)[col - 1])
            if col == _CHECKPOINTS:
                return tuple(row.checkpoints or (-1, 0))
            return self._cells[index.row()][col]
        if role == Qt.ItemDataRole.TextAlignmentRole and index.column() in _NUMERIC | {_CHECKPOINTS}:
            return int(Qt.AlignmentFlag.AlignRight | Qt.AlignmentFlag.AlignVCenter)
        return None

    def headerData(self, section: int, orientation, role: int = Qt.ItemDataRole.DisplayRole):  # noqa: N802
        if role != Qt.ItemDataRole.DisplayRole:
            return None
        if orientation == Qt.Orientation.Horizontal:
            return TABLE_COLUMNS[section]
        return None

    def cell_text(self, robot: int, column: str) -> str:
        """The text in ``column`` of ``robot``'s row (tests read the table through this)."""
        return self._cells[robot][TABLE_COLUMNS.index(column)]


class _SortProxy(QSortFilterProxyModel):
    def lessThan(self, left: QModelIndex | QPersistentModelIndex,  # noqa: N802
                 right: QModelIndex | QPersistentModelIndex) -> bool:
        a = self.sourceModel().data(left, Qt.ItemDataRole.UserRole)
        b = self.sourceModel().data(right, Qt.ItemDataRole.UserRole)
        try:
            return a < b
        except TypeError:
            return str(a) < str(b)


class RobotTable(QTableView):
    """The robot table; emits ``robot_selected(id)`` when the user picks a row."""

    robot_selected = Signal(int)

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.source = RobotTableModel(self)
        self.proxy = _SortProxy(self)
        self.proxy.setSourceModel(self.source)
        self.setModel(self.proxy)
        self.setSortingEnabled(True)
        self.sortByColumn(0, Qt.SortOrder.AscendingOrder)
        self.setSelectionBehavior(QAbstractItemView.SelectionBehavior.SelectRows)
        self.setSelectionMode(QAbstractItemView.SelectionMode.SingleSelection)
        self.setEditTriggers(QAbstractItemView.EditTrigger.NoEditTriggers)
        self.setAlternatingRowColors(True)
        self.verticalHeader().setVisible(False)
        self.verticalHeader().setDefaultSectionSize(20)
        self.horizontalHeader().setSectionResizeMode(QHeaderView.ResizeMode.ResizeToContents)
        self._quiet = False
        self.selectionModel().selectionChanged.connect(self._on_selection)

    def set_rows(self, rows: list[RobotRow]) -> None:
        self._quiet = True
        try:
            self.source.set_rows(rows)
        finally:
            self._quiet = False

    def select_robot(self, robot: int | None) -> None:
        """Highlight ``robot``'s row (None clears) without emitting ``robot_selected``."""
        self._quiet = True
        try:
            selection = self.selectionModel()
            if robot is None or not 0 <= robot < self.source.rowCount():
                selection.clearSelection()
                return
            index = self.proxy.mapFromSource(self.source.index(robot, 0))
            selection.select(index, QItemSelectionModel.SelectionFlag.ClearAndSelect
                             | QItemSelectionModel.SelectionFlag.Rows)
            self.scrollTo(index, QAbstractItemView.ScrollHint.PositionAtCenter)
        finally:
            self._quiet = False

    def selected_robot(self) -> int | None:
        rows = self.selectionModel().selectedRows()
        if not rows:
            return None
        return self.proxy.mapToSource(rows[0]).row()

    def _on_selection(self, *_args) -> None:
        if self._quiet:
            return
        robot = self.selected_robot()
        if robot is not None:
            self.robot_selected.emit(robot)


class _Chart(FigureCanvasQTAgg):
    """One matplotlib figure with one or two axes of per-step metrics."""

    def __init__(self, metrics: list[str], parent: QWidget | None = None) -> None:
        self.figure = Figure(figsize=(6, 2.4), dpi=90)
        super().__init__(self.figure)
        self.setParent(parent)
        self.metrics = list(metrics)
        self._build()

    def _build(self) -> None:
        self.figure.clear()
        self.axes = self.figure.subplots(1, len(self.metrics), squeeze=False)[0]
        # Fixed margins: a constrained layout would double the cost of every redraw.
        self.figure.subplots_adjust(left=0.06, right=0.99, bottom=0.2, top=0.95, wspace=0.15)
        self._cursor_lines = []
        for ax, metric in zip(self.axes, self.metrics, strict=True):
            ax.xaxis.set_major_locator(MaxNLocator(integer=True))
            ax.set_xlabel("step")
            ax.set_ylabel(CHART_METRICS[metric])
            ax.grid(True, alpha=0.3)
            self._cursor_lines.append(ax.axvline(0, color="0.5", lw=0.8, ls="--"))

    def set_metric(self, index: int, metric: str) -> None:
        self.metrics[index] = metric
        self._build()

    def redraw(self, runs: list[RunSeries], cursor: int) -> None:
        for ax, metric, line in zip(self.axes, self.metrics, self._cursor_lines, strict=True):
            for artist in list(ax.lines):
                if artist is not line:
                    artist.remove()
            plotted = False
            for k, run in enumerate(runs):
                x, y = run.column(metric)
                keep = ~np.isnan(y)
                if keep.any():
                    # distinct marker / dashes / width: identical runs both stay visible
                    ax.plot(x[keep], y[keep], label=run.label, color=f"C{k % 10}",
                            **line_style(k))
                    plotted = True
            line.set_xdata([cursor, cursor])
            if metric.startswith(("hl_", "ll_")) and plotted:
                ax.set_yscale("symlog", linthresh=1.0)
            last = max([cursor, 1] + [max(run.steps) for run in runs if run.steps])
            ax.set_xlim(-0.5, last + 0.5)
            ax.relim()
            ax.autoscale_view(scalex=False)
            legend = ax.get_legend()
            if legend is not None:
                legend.remove()
            if plotted:
                ax.legend(fontsize="small", loc="upper right")
        self.draw_idle()

    def series(self, index: int = 0) -> dict[str, tuple[np.ndarray, np.ndarray]]:
        """The plotted lines of axes ``index``: label -> (x, y) (tests read charts through this)."""
        ax = self.axes[index]
        return {ln.get_label(): (np.asarray(ln.get_xdata(), float), np.asarray(ln.get_ydata(), float))
                for ln in ax.lines if ln not in self._cursor_lines}


class ChartsPanel(QTabWidget):
    """Runtime + sum of costs (one tab), node counts (another)."""

    def __init__(self, parent: QWidget | None = None) -> None:
        super().__init__(parent)
        self.main = _Chart(["runtime_s", "sum_of_costs"])
        self.addTab(self.main, "Runtime and sum of costs")
        nodes = QWidget()
        layout = QVBoxLayout(nodes)
        layout.setContentsMargins(2, 2, 2, 2)
        self.node_metric = QComboBox()
        for key in ("hl_expanded", "hl_generated", "ll_expanded", "ll_generated"):
            self.node_metric.addItem(CHART_METRICS[key], key)
        self.nodes = _Chart(["hl_expanded"])
        layout.addWidget(self.node_metric)
        layout.addWidget(self.nodes)
        self.addTab(nodes, "Node counts")
        self.node_metric.currentIndexChanged.connect(self._metric_changed)
        self._runs: list[RunSeries] = []
        self._cursor = 0

    def _metric_changed(self, _index: int) -> None:
        self.nodes.set_metric(0, self.node_metric.currentData())
        self.nodes.redraw(self._runs, self._cursor)

    def redraw(self, runs: list[RunSeries], cursor: int) -> None:
        self._runs, self._cursor = runs, cursor
        self.main.redraw(runs, cursor)
        self.nodes.redraw(runs, cursor)

    def move_cursor(self, cursor: int) -> None:
        """Move the dashed "current step" line; drawn with the next redraw (see ``refresh``)."""
        self._cursor = cursor
        for chart in (self.main, self.nodes):
            for line in chart._cursor_lines:
                line.set_xdata([cursor, cursor])


__all__ = ["ChartsPanel", "RobotTable", "RobotTableModel"]
