"""The paper's three static layouts of uneven density, and users read from a CSV file.

The paper shows the layouts only as pictures and gives no counts (MODEL.md settles 1000
users). Each layout puts `DENSE_SHARE` of the users in its dense parts and spreads the
rest uniformly over the area as a sparse background:

- ``clusters``: five circular crowds of different radius and weight;
- ``cross``: two roads crossing off-centre, users along them;
- ``edge``: users crowded along the southern edge, thinning out northwards.

Layouts are pure functions of (n, width, height, rng): the same seed gives the same
users.
"""

from __future__ import annotations

import csv
from collections.abc import Callable
from pathlib import Path

import numpy as np

from zuav.errors import InputError, read_user_text

DENSE_SHARE = 0.85
"""Share of the users in a layout's dense parts; the rest is a uniform background."""

# (centre x, centre y, radius) as fractions of the area, and each cluster's weight.
_CLUSTERS = np.array([
    (0.25, 0.72, 0.07),
    (0.70, 0.78, 0.05),
    (0.55, 0.40, 0.09),
    (0.18, 0.22, 0.05),
    (0.84, 0.20, 0.06),
])
_CLUSTER_WEIGHTS = np.array([0.30, 0.15, 0.30, 0.10, 0.15])


def _split(n: int) -> tuple[int, int]:
    dense = int(round(DENSE_SHARE * n))
    return dense, n - dense


def _background(n: int, w: float, h: float, rng: np.random.Generator) -> np.ndarray:
    return rng.uniform((0.0, 0.0), (w, h), size=(n, 2))


def clusters(n: int, w: float, h: float, rng: np.random.Generator) -> np.ndarray:
    """Users in five circular clusters (uniform in each disc) over a sparse background."""
    dense, sparse = _split(n)
    which = rng.choice(len(_CLUSTERS), size=dense, p=_CLUSTER_WEIGHTS)
    cx, cy, r = (_CLUSTERS[which, k] for k in range(3))
    radius = r * min(w, h) * np.sqrt(rng.uniform(size=dense))
    angle = rng.uniform(0, 2 * np.pi, size=dense)
    pts = np.column_stack((cx * w + radius * np.cos(angle), cy * h + radius * np.sin(angle)))
    return np.vstack((pts, _background(sparse, w, h, rng)))


def cross(n: int, w: float, h: float, rng: np.random.Generator) -> np.ndarray:
    """Users along two crossing roads 120 m wide, busier near the crossing."""
    dense, sparse = _split(n)
    road_half_width = 60.0
    horizontal = rng.uniform(size=dense) < 0.5
    # Position along the road: a triangular law peaking at the crossing point.
    along_x = rng.triangular(0, 0.45 * w, w, size=dense)
    along_y = rng.triangular(0, 0.55 * h, h, size=dense)
    across = rng.uniform(-road_half_width, road_half_width, size=dense)
    x = np.where(horizontal, along_x, 0.45 * w + across)
    y = np.where(horizontal, 0.55 * h + across, along_y)
    return np.vstack((np.column_stack((x, y)), _background(sparse, w, h, rng)))


def edge(n: int, w: float, h: float, rng: np.random.Generator) -> np.ndarray:
    """Users crowded along the southern edge (y near 0), density decaying northwards."""
    dense, sparse = _split(n)
    x = rng.uniform(0, w, size=dense)
    y = rng.exponential(0.08 * h, size=dense)
    return np.vstack((np.column_stack((x, y)), _background(sparse, w, h, rng)))


LAYOUTS: dict[str, Callable[[int, float, float, np.random.Generator], np.ndarray]] = {
    "clusters": clusters,
    "cross": cross,
    "edge": edge,
}


def layout(name: str, n: int, width: float, height: float, seed: int) -> np.ndarray:
    """The (n, 2) positions of layout `name`, clipped into the area."""
    rng = np.random.default_rng([seed, 0x05E75])
    xy = LAYOUTS[name](n, width, height, rng)
    return np.clip(xy, (0.0, 0.0), (width, height))


def _number(cell: str) -> bool:
    try:
        float(cell)
    except ValueError:
        return False
    return True


def _delimiter(line: str) -> str:
    """The separator of a users file, from its first line: a semicolon (a spreadsheet
    saved where the decimal mark is a comma: ``12,5;30``), a tab, else a comma."""
    return ";" if ";" in line else "\t" if "\t" in line else ","


def read_csv(path: str | Path, width: float, height: float) -> np.ndarray:
    """Users from a CSV of ``x,y`` per line, in metres; empty lines and lines starting
    with ``#`` are skipped.

    The first other line may be a header: ``x,y``, or any columns among which are ``x``
    and ``y`` (``id,x,y``, ``y,x``: the columns are then taken by name). The separator
    may be a comma, a semicolon (and then the decimal mark a comma, as a spreadsheet
    saves it in much of Europe: ``12,5;30``) or a tab, as the first line has it.

    Raises InputError naming the file and line for anything it cannot use.
    """
    p = Path(path)
    text = read_user_text(p, "users file", InputError)
    lines = text.splitlines()
    first = next((x for x in lines if x.strip() and not x.lstrip().startswith("#")), "")
    sep = _delimiter(first)
    shown = {",": "x,y", ";": "x;y", "\t": "x<tab>y"}[sep]
    columns, width_of_row, header_seen = (0, 1), 2, False
    rows = []
    for lineno, row in enumerate(csv.reader(lines, delimiter=sep), start=1):
        if not row or all(not c.strip() for c in row) or row[0].lstrip().startswith("#"):
            continue
        cells = [c.strip() for c in row]
        if sep == ";":
            cells = [c.replace(",", ".") for c in cells]
        if not header_seen and not rows:
            header_seen = True
            while cells and not cells[-1]:
                cells.pop()
            names = [c.lower() for c in cells]
            if not all(_number(c) for c in cells):
                if "x" not in names or "y" not in names:
                    raise InputError(f"users file {p} line {lineno}: a header with no x and "
                                     f"y columns: {row!r}")
                columns, width_of_row = (names.index("x"), names.index("y")), len(cells)
                continue
        while len(cells) > width_of_row and not cells[-1]:
            cells.pop()  # a spreadsheet's empty columns after the last: "10,20,,"
        if len(cells) != width_of_row:
            raise InputError(f"users file {p} line {lineno}: expected "
                             f"{shown if width_of_row == 2 else f'{width_of_row} columns'}"
                             f", got {row!r}")
        try:
            x, y = float(cells[columns[0]]), float(cells[columns[1]])
        except ValueError:
            raise InputError(f"users file {p} line {lineno}: not two numbers: "
                             f"{sep.join(row)!r}") from None
        if not (np.isfinite(x) and np.isfinite(y)):
            raise InputError(f"users file {p} line {lineno}: ({x:g}, {y:g}) is not a "
                             "finite position")
        if not (0 <= x <= width and 0 <= y <= height):
            raise InputError(f"users file {p} line {lineno}: ({x:g}, {y:g}) is outside the "
                             f"{width:g} x {height:g} m area")
        rows.append((x, y))
    if not rows:
        raise InputError(f"users file {p} has no users")
    return np.array(rows, dtype=np.float64)
