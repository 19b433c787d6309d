"""Boards and their pinout tables: the supported boards (:data:`BOARDS`) and the parser and checks
of the pin tables in ``constraints/BOARD.md`` (:func:`load_pinout`, :func:`check_pinout`), which
turn a table into the amaranth Resources of the board (:func:`pinout_resources`). That table is
the only copy of the pin map.
"""

import re
from dataclasses import dataclass, field
from pathlib import Path

from amaranth.build import Resource, Pins, Attrs

from contract.params import PIN_NAMES
from .top import INPUT_NAMES, OUTPUT_NAMES

__all__ = ["BOARDS", "Board", "SIGNALS", "COLUMNS", "PinRow", "load_pinout", "check_pinout",
           "pinout_resources"]

CONSTRAINTS = Path(__file__).resolve().parent.parent / "constraints"

#: Every signal a pinout table must define, with its direction.
SIGNALS = {**{name: "in" for name in (*PIN_NAMES, *INPUT_NAMES)},
           **{name: "out" for name in OUTPUT_NAMES}}

#: The pinout table's header row.
COLUMNS = ("signal", "pin", "direction", "io standard / attrs", "description")


# ---------------------------------------------------------------------------------------------
# Boards

def _ulx3s_header(platform, header):
    """``GP4`` -> ball, via the ``gpio_0`` connector (``4+``); ``GN4`` -> ``4-``."""
    match = re.fullmatch(r"G([PN])(\d+)", header)
    if not match:
        raise ValueError(f"ULX3S header pin {header!r} is not GPn or GNn")
    key = match.group(2) + ("+" if match.group(1) == "P" else "-")
    return ("gpio", 0), key


def _hx8k_header(platform, header):
    """``J2.4`` -> ball, via the ``j_2`` connector (pin ``4``)."""
    match = re.fullmatch(r"J(\d)\.(\d+)", header)
    if not match:
        raise ValueError(f"iCE40HX8K-B-EVN header pin {header!r} is not Jn.pin")
    return ("j", int(match.group(1))), match.group(2)


@dataclass(frozen=True)
class Board:
    """One supported board: its amaranth-boards platform class and its pinout table."""
    name: str
    platform: str          # class name in amaranth_boards.<module>
    module: str
    header: object = field(repr=False)   # header pin name -> ((connector, number), pin key)

    @property
    def pinout_path(self):
        return CONSTRAINTS / f"{self.name}.md"

    def make_platform(self):
        import importlib
        cls = getattr(importlib.import_module(f"amaranth_boards.{self.module}"), self.platform)
        return cls()


BOARDS = {
    "ulx3s-25f": Board("ulx3s-25f", "ULX3S_25F_Platform", "ulx3s", _ulx3s_header),
    "icehx8k-evn": Board("icehx8k-evn", "ICE40HX8KBEVNPlatform", "ice40_hx8k_b_evn", _hx8k_header),
}


# ---------------------------------------------------------------------------------------------
# Pinout tables

@dataclass(frozen=True)
class PinRow:
    """One row of a pinout table."""
    signal: str
    header: str        # header pin name, e.g. "GP4" or "J2.4"
    ball: str          # FPGA package pin, e.g. "A7"
    direction: str     # "in" or "out"
    invert: bool       # "active low": the pin is inverted
    attrs: dict
    description: str
    line: int


def _cells(line):
    return [cell.strip() for cell in line.strip().strip("|").split("|")]


def _attr_value(text):
    return int(text) if re.fullmatch(r"-?\d+", text) else text


def load_pinout(path):
    """Parse the pinout table of ``path`` into a list of :class:`PinRow`.

    The table is the first Markdown table whose header row is :data:`COLUMNS`. Raises
    ``ValueError`` on a malformed row.
    """
    path = Path(path)
    lines = path.read_text().splitlines()
    for start, line in enumerate(lines):
        if line.lstrip().startswith("|") and tuple(c.lower() for c in _cells(line)) == COLUMNS:
            break
    else:
        raise ValueError(f"{path}: no pinout table with the columns {' | '.join(COLUMNS)}")
    if start + 1 >= len(lines) or not re.fullmatch(r"[\s|:-]+", lines[start + 1]):
        raise ValueError(f"{path}:{start + 2}: expected the table's separator row")

    rows = []
    for number, line in enumerate(lines[start + 2:], start + 3):
        if not line.lstrip().startswith("|"):
            break
        cells = _cells(line)
        if len(cells) != len(COLUMNS):
            raise ValueError(f"{path}:{number}: {len(cells)} cells, expected {len(COLUMNS)}")
        signal, pin, direction, attrs, description = cells
        if not re.fullmatch(r"[a-z][a-z0-9_]*", signal):
            raise ValueError(f"{path}:{number}: bad signal name {signal!r}")
        match = re.fullmatch(r"(\S+)\s*\(\s*([A-Z]+\d+)\s*\)", pin)
        if not match:
            raise ValueError(f"{path}:{number}: pin {pin!r} is not 'HEADER (BALL)'")
        match_dir = re.fullmatch(r"(in|out)(\s*,\s*active low)?", direction)
        if not match_dir:
            raise ValueError(f"{path}:{number}: direction {direction!r} is not "
                             "'in', 'out', 'in, active low' or 'out, active low'")
        attr_dict = {}
        for item in attrs.replace(",", " ").split():
            key, sep, value = item.partition("=")
            if not sep or not key or not value:
                raise ValueError(f"{path}:{number}: attribute {item!r} is not KEY=VALUE")
            if key in attr_dict:
                raise ValueError(f"{path}:{number}: attribute {key} given twice")
            attr_dict[key] = _attr_value(value)
        rows.append(PinRow(signal=signal, header=match.group(1), ball=match.group(2),
                           direction=match_dir.group(1), invert=bool(match_dir.group(2)),
                           attrs=attr_dict, description=description, line=number))
    return rows


def check_pinout(rows, *, path="pinout"):
    """Check a parsed table on its own: no duplicate signal, header pin or ball; every signal
    of :data:`SIGNALS` present, with its direction, and no other. Raises ``ValueError``."""
    errors = []
    for attr in ("signal", "header", "ball"):
        seen = {}
        for row in rows:
            value = getattr(row, attr)
            if value in seen:
                errors.append(f"{path}:{row.line}: {attr} {value} already on line {seen[value]}")
            seen.setdefault(value, row.line)
    names = {row.signal for row in rows}
    for name in SIGNALS.keys() - names:
        errors.append(f"{path}: signal {name} missing")
    for name in names - SIGNALS.keys():
        errors.append(f"{path}: unknown signal {name}")
    for row in rows:
        if row.signal in SIGNALS and row.direction != SIGNALS[row.signal]:
            errors.append(f"{path}:{row.line}: {row.signal} must be '{SIGNALS[row.signal]}'")
    if errors:
        raise ValueError("\n".join(errors))


def _board_balls(platform):
    """Balls already used by the platform's own resources (connector pins resolved)."""
    balls = {}

    def walk(owner, ios):
        for item in ios:
            if isinstance(item, Pins):
                names = [item.names]
            elif hasattr(item, "p") and hasattr(item, "n"):   # DiffPairs
                names = [item.p.names, item.n.names]
            elif hasattr(item, "ios"):                        # Subsignal
                walk(owner, item.ios)
                continue
            else:
                continue
            for group in names:
                for name in group:
                    while ":" in name:
                        name = platform._conn_pins[name]
                    balls.setdefault(name, owner)

    for (name, number), resource in platform.resources.items():
        walk(f"{name}#{number}", resource.ios)
    return balls


def pinout_resources(board, platform, rows=None):
    """The amaranth Resources of ``board``'s pinout table, checked against ``platform``.

    Each row becomes ``Resource(signal, 0, Pins(key, dir, invert, conn=header connector),
    Attrs(...))``; the ball in the table must be the one amaranth-boards' connector gives for
    the header pin, and no other resource of the platform may use it.
    """
    path = board.pinout_path
    if rows is None:
        rows = load_pinout(path)
    check_pinout(rows, path=path)
    used = _board_balls(platform)
    resources, errors = [], []
    for row in rows:
        (conn_name, conn_number), key = board.header(platform, row.header)
        connector = platform.connectors.get((conn_name, conn_number))
        if connector is None or key not in connector.mapping:
            errors.append(f"{path}:{row.line}: {row.header} is not a pin of the board's headers")
            continue
        if connector.mapping[key] != row.ball:
            errors.append(f"{path}:{row.line}: {row.header} is ball {connector.mapping[key]}, "
                          f"not {row.ball}")
        if row.ball in used:
            errors.append(f"{path}:{row.line}: ball {row.ball} is used by the board's "
                          f"{used[row.ball]}")
        resources.append(Resource(
            row.signal, 0,
            Pins(key, dir="i" if row.direction == "in" else "o", invert=row.invert,
                 conn=(conn_name, conn_number), assert_width=1),
            Attrs(**row.attrs)))
    if errors:
        raise ValueError("\n".join(errors))
    return resources
