"""Tables of results: columns declared once, rendered as Markdown, plain text or (:mod:`adr1.viz.report`) HTML.

A :class:`Column` says where a value sits in a result mapping (a dotted key path), how it is
scaled and how it is shown (a number with ``digits`` decimals, an interval dict as
``[low, high]``, a signed difference); :meth:`Table.of` turns named results (say ``pdm.json``
contents keyed by planner) into a :class:`Table` of cells, which every renderer formats the same
way. The module is plain Python at the bottom layer, so the packages that produce results
(planning, benchmark) declare their columns next to the data and the renderers above share them.
"""

from __future__ import annotations

import math
import re
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, replace
from typing import Any

Cell = str | float | int | None
"""A table cell: text, a number, or ``None`` (shown as ``n/a``)."""
NOT_AVAILABLE = "n/a"
"""What a ``None`` (or NaN) cell shows."""
DIRECTIONS = ("higher", "lower")
"""How a highlighted column's best value is chosen: ``higher`` or ``lower`` is better."""
SHOWN = ("number", "interval", "signed")
"""How a column shows its value: a number, an interval dict's ``[low, high]``, a signed number (``+1.2``)."""


def interval_text(interval: Mapping[str, Any] | Sequence[float] | None, scale: float = 1.0, digits: int = 1) -> str:
    """``[low, high]`` of an interval dict (``low``/``high``) or pair, times ``scale``; ``n/a`` without bounds."""
    if interval is None:
        return NOT_AVAILABLE
    low, high = (interval["low"], interval["high"]) if isinstance(interval, Mapping) else interval
    if low is None or high is None:
        return NOT_AVAILABLE
    return f"[{scale * low:.{digits}f}, {scale * high:.{digits}f}]"


def lookup(result: Mapping[str, Any], key: str) -> Any:
    """The value at the dotted ``key`` path (``"risk.recall"``; integers index lists); ``None`` if absent."""
    value: Any = result
    for part in key.split("."):
        if isinstance(value, Mapping):
            if part not in value:
                return None
            value = value[part]
        elif isinstance(value, (list, tuple)) and re.fullmatch(r"-?\d+", part):
            if not -len(value) <= int(part) < len(value):
                return None
            value = value[int(part)]
        else:
            return None
    return value


@dataclass(frozen=True)
class Column:
    """One column of a result table: ``header``, the dotted ``key`` of its value, ``scale``, ``digits`` and ``shown``.

    ``shown``: ``number`` (numbers times ``scale``, bools and text as they are), ``interval`` (the
    key holds an interval dict or a ``[low, high]`` pair: ``[low, high]`` times ``scale``) or ``signed`` (a number with its
    sign, for differences). ``highlight`` (``higher`` / ``lower``) bolds a number column's best value.
    """

    header: str
    key: str
    scale: float = 1.0
    digits: int = 1
    shown: str = "number"
    highlight: str | None = None

    def __post_init__(self) -> None:
        if self.shown not in SHOWN:
            raise ValueError(f"column {self.header!r}: shown must be one of {SHOWN}, got {self.shown!r}")
        if self.highlight is not None and (self.highlight not in DIRECTIONS or self.shown != "number"):
            raise ValueError(f"column {self.header!r}: highlight must be one of {DIRECTIONS} on a number column")

    def cell(self, result: Mapping[str, Any], where: str = "result") -> Cell:
        """This column's cell for one result mapping (a missing key gives ``None``)."""
        value = lookup(result, self.key)
        if self.shown == "interval":
            if value is not None and not isinstance(value, (Mapping, list, tuple)):
                raise ValueError(f"{where}: key {self.key!r} holds a {type(value).__name__}, not an interval")
            return interval_text(value, self.scale, self.digits)
        if value is not None and not isinstance(value, (str, int, float)):
            raise ValueError(f"{where}: key {self.key!r} holds a {type(value).__name__}, not a single value")
        if isinstance(value, (int, float)) and not isinstance(value, bool) and self.scale != 1.0:
            value = value * self.scale
        if self.shown == "signed":
            return NOT_AVAILABLE if value is None else f"{value:+.{self.digits}f}"
        return value

    def nested(self, prefix: str, label: str = "") -> Column:
        """The same column for results nested under ``prefix`` (a dotted key), its header led by ``label``."""
        return replace(self, key=f"{prefix}.{self.key}", header=f"{label} {self.header}".strip())


def rows_from_results(results: Mapping[str, Mapping[str, Any]], columns: Sequence[Column]) -> list[list[Cell]]:
    """Table rows from named result mappings: ``[name, one cell per column]`` per result, in ``results``' order."""
    return [[name, *(c.cell(result, f"results[{name!r}]") for c in columns)] for name, result in results.items()]


@dataclass
class Table:
    """A table: ``columns`` names, ``rows`` of cells (one per column), an optional ``caption``.

    Floats are shown with ``digits`` decimals (one int for every column, or one per column),
    ints as they are, ``None`` and NaN as :data:`NOT_AVAILABLE`, bools as ``yes`` / ``no``,
    strings verbatim. ``highlight`` maps column names to ``"higher"`` or ``"lower"``: the best
    number of that column (compared as shown, so equal-looking values tie) is bold in every row
    holding it; non-numeric cells are ignored.
    """

    columns: list[str]
    rows: list[list[Cell]]
    caption: str = ""
    highlight: dict[str, str] | None = None
    digits: int | list[int] = 2

    def __post_init__(self) -> None:
        if not self.columns:
            raise ValueError(f"table {self.caption!r}: needs at least one column")
        digits = self.digits if isinstance(self.digits, list) else [self.digits]
        if isinstance(self.digits, list) and len(digits) != len(self.columns):
            raise ValueError(f"table {self.caption!r}: {len(digits)} digits for {len(self.columns)} columns")
        for d in digits:
            if isinstance(d, bool) or not isinstance(d, int) or d < 0:
                raise ValueError(f"table {self.caption!r}: digits must be an int >= 0, got {d!r}")
        for n, row in enumerate(self.rows):
            if len(row) != len(self.columns):
                raise ValueError(f"table {self.caption!r}: row {n} has {len(row)} cells for {len(self.columns)} columns")
            for c, cell in enumerate(row):
                if cell is not None and not isinstance(cell, (str, int, float)):
                    raise ValueError(
                        f"table {self.caption!r}: row {n} column {self.columns[c]!r} holds a "
                        f"{type(cell).__name__}; cells are str, int, float or None"
                    )
        for name, direction in (self.highlight or {}).items():
            if name not in self.columns:
                raise ValueError(f"table {self.caption!r}: highlight column {name!r} is not one of {self.columns}")
            if direction not in DIRECTIONS:
                raise ValueError(f"table {self.caption!r}: highlight direction of {name!r} must be one of {DIRECTIONS}, got {direction!r}")

    @classmethod
    def of(cls, results: Mapping[str, Mapping[str, Any]], columns: Sequence[Column], label: str, caption: str = "") -> Table:
        """One row per named result: a first column ``label`` holding the name, then ``columns``."""
        return cls(
            [label, *(c.header for c in columns)],
            rows_from_results(results, columns),
            caption,
            {c.header: c.highlight for c in columns if c.highlight} or None,
            [0, *(c.digits for c in columns)],
        )

    def column_digits(self, column: int) -> int:
        """The decimals floats of column ``column`` show."""
        return self.digits[column] if isinstance(self.digits, list) else self.digits

    def format_cell(self, cell: Cell, column: int = 0) -> str:
        """The text a cell of column ``column`` shows (not yet escaped)."""
        if cell is None:
            return NOT_AVAILABLE
        if isinstance(cell, bool):
            return "yes" if cell else "no"
        if isinstance(cell, float):
            return NOT_AVAILABLE if math.isnan(cell) else f"{cell:.{self.column_digits(column)}f}"
        return str(cell)

    def _shown_value(self, cell: Cell, column: int) -> float | None:
        """The number a cell shows, for highlighting (``None`` for text, bools, None, NaN)."""
        if isinstance(cell, bool) or not isinstance(cell, (int, float)) or math.isnan(cell):
            return None
        return float(cell) if isinstance(cell, int) else round(float(cell), self.column_digits(column))

    def best_rows(self, column: str) -> set[int]:
        """Indices of the rows holding ``column``'s best shown value (its ``highlight`` direction)."""
        direction = (self.highlight or {})[column]
        c = self.columns.index(column)
        values = {n: v for n, row in enumerate(self.rows) if (v := self._shown_value(row[c], c)) is not None}
        if not values:
            return set()
        best = max(values.values()) if direction == "higher" else min(values.values())
        return {n for n, v in values.items() if v == best}

    def shown_rows(self) -> list[list[tuple[str, bool]]]:
        """Every cell as ``(text, bold)``: its text and whether it is its highlighted column's best."""
        best = {self.columns.index(c): self.best_rows(c) for c in self.highlight or {}}
        return [[(self.format_cell(cell, c), n in best.get(c, ())) for c, cell in enumerate(row)] for n, row in enumerate(self.rows)]

    def to_markdown(self) -> str:
        """A Markdown (GitHub) table; best values bold, ``|`` in text escaped."""

        def line(cells: Sequence[str]) -> str:
            return "| " + " | ".join(c.replace("|", "\\|") for c in cells) + " |"

        rows = [line([f"**{text}**" if bold else text for text, bold in row]) for row in self.shown_rows()]
        return "\n".join([line(self.columns), "|" + "---|" * len(self.columns), *rows])

    def to_text(self) -> str:
        """A fixed-width text table for a terminal: the first column left-aligned, the others right-aligned."""
        cells = [self.columns, *([text for text, _ in row] for row in self.shown_rows())]
        widths = [max(len(r[c]) for r in cells) for c in range(len(self.columns))]
        lines = ["  ".join(t.ljust(w) if c == 0 else t.rjust(w) for c, (t, w) in enumerate(zip(r, widths))).rstrip() for r in cells]
        return "\n".join([lines[0], "-" * len(lines[0]), *lines[1:]])
