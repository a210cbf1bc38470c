"""The static layouts of uneven density, and users read from a CSV file."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from zuav.config import Settings
from zuav.errors import InputError
from zuav.model.users import StaticUsers
from zuav.scenarios import build_user_source, static

W = H = 3000.0
LAYOUTS = sorted(static.LAYOUTS)


def test_the_three_layouts_exist() -> None:
    assert LAYOUTS == ["clusters", "cross", "edge"]


@pytest.mark.parametrize("name", LAYOUTS)
def test_layout_is_seeded(name: str) -> None:
    a = static.layout(name, 500, W, H, seed=1)
    b = static.layout(name, 500, W, H, seed=1)
    c = static.layout(name, 500, W, H, seed=2)
    assert np.array_equal(a, b)
    assert not np.array_equal(a, c)


@pytest.mark.parametrize("name", LAYOUTS)
@pytest.mark.parametrize("n", [1, 7, 1000])
def test_layout_count_and_inside(name: str, n: int) -> None:
    xy = static.layout(name, n, 2000.0, 1000.0, seed=0)
    assert xy.shape == (n, 2)
    assert ((xy[:, 0] >= 0) & (xy[:, 0] <= 2000.0)).all()
    assert ((xy[:, 1] >= 0) & (xy[:, 1] <= 1000.0)).all()


@pytest.mark.parametrize("seed", [0, 1, 2])
@pytest.mark.parametrize("name", LAYOUTS)
def test_layouts_are_uneven(name: str, seed: int) -> None:
    xy = static.layout(name, 1000, W, H, seed=seed)
    counts, _, _ = np.histogram2d(xy[:, 0], xy[:, 1], bins=10, range=[[0, W], [0, H]])
    top = np.sort(counts.ravel())[::-1][:10].sum() / len(xy)
    # Uniform users would put about 10 % of the users in the densest 10 % of the cells
    # (a little more by chance); these layouts put most of them there.
    assert top > 0.45


def best_band(v: np.ndarray, half: float = 100.0) -> np.ndarray:
    """The users within `half` m of the centre line of the busiest band along v."""
    centres = np.arange(0.0, W + 1, 10.0)
    counts = [(np.abs(v - c) <= half).sum() for c in centres]
    c = centres[int(np.argmax(counts))]
    return np.abs(v - c) <= half


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_cross_is_dense_along_two_roads(seed: int) -> None:
    xy = static.layout("cross", 1000, W, H, seed=seed)
    # One horizontal and one vertical band 200 m wide: together at most 2 * 200 / 3000 = 13 %
    # of the area, yet they hold most of the users.
    on_roads = best_band(xy[:, 1]) | best_band(xy[:, 0])
    assert on_roads.mean() > 0.7
    assert best_band(xy[:, 1]).mean() > 0.3 and best_band(xy[:, 0]).mean() > 0.3


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_edge_is_dense_near_y0(seed: int) -> None:
    xy = static.layout("edge", 1000, W, H, seed=seed)
    near = (xy[:, 1] < 0.1 * H).mean()
    far = (xy[:, 1] > 0.9 * H).mean()
    assert near > 0.5
    assert near > 10 * far
    # The density decays northwards: each third holds fewer users than the one below it.
    thirds = np.histogram(xy[:, 1], bins=3, range=(0, H))[0]
    assert thirds[0] > thirds[1] > thirds[2] * 0.9
    assert thirds[0] > 5 * thirds[2]


def test_clusters_dense_spots_are_not_on_one_line() -> None:
    xy = static.layout("clusters", 1000, W, H, seed=0)
    # Unlike the cross, no pair of 200 m bands holds most users: the crowds are spread out.
    assert (best_band(xy[:, 1]) | best_band(xy[:, 0])).mean() < 0.6


def write(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "users.csv"
    p.write_text(text, encoding="utf-8")
    return p


def test_csv_with_header_comments_and_blank_lines(tmp_path: Path) -> None:
    p = write(tmp_path, "x,y\n10,20\n\n# a comment\n 30.5 , 40\n3000,0\n")
    xy = static.read_csv(p, W, H)
    assert xy.tolist() == [[10.0, 20.0], [30.5, 40.0], [3000.0, 0.0]]
    assert xy.dtype == np.float64


def test_csv_without_header(tmp_path: Path) -> None:
    assert static.read_csv(write(tmp_path, "1,2\n3,4"), W, H).tolist() == [[1, 2], [3, 4]]


def test_csv_as_a_spreadsheet_saves_it(tmp_path: Path) -> None:
    # "CSV UTF-8" from Excel or Notepad: a byte order mark first, CRLF line ends.
    p = tmp_path / "users.csv"
    p.write_bytes(b"\xef\xbb\xbfx,y\r\n10,20\r\n30,40\r\n")
    assert static.read_csv(p, W, H).tolist() == [[10.0, 20.0], [30.0, 40.0]]


def test_csv_as_utf_16(tmp_path: Path) -> None:
    # Excel's "Unicode Text", Windows PowerShell's `>`: UTF-16 with a byte order mark.
    p = tmp_path / "users.csv"
    p.write_bytes("x,y\r\n10,20\r\n30,40\r\n".encode("utf-16"))
    assert static.read_csv(p, W, H).tolist() == [[10.0, 20.0], [30.0, 40.0]]


@pytest.mark.parametrize("text", [
    "x;y\n12,5;30\n100;200,25\n",           # a spreadsheet where the decimal mark is a comma
    "x\ty\n12.5\t30\n100\t200.25\n",       # tabs
    "# exported\nid,X,Y,name\n7,12.5,30,a\n8,100,200.25,b\n",  # more columns, by name
    "y,x\n30,12.5\n200.25,100\n",          # the columns the other way round
    "x,y,,\n12.5,30,,\n100,200.25\n",       # a spreadsheet's empty columns after the last
])
def test_csv_as_other_programs_write_it(tmp_path: Path, text: str) -> None:
    assert static.read_csv(write(tmp_path, text), W, H).tolist() == [[12.5, 30.0],
                                                                      [100.0, 200.25]]


def test_csv_header_without_x_and_y(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="line 1: a header with no x and y columns"):
        static.read_csv(write(tmp_path, "lon,lat\n-6.2,53.3\n"), W, H)


@pytest.mark.parametrize("text, line", [
    ("1,2\nabc,3\n", 2),
    ("1,2\n3,4,5\n", 2),
    ("1\n", 1),
    ("x,y\n1,2\n5,6\nx,y\n", 4),  # a header is only allowed on the first line
])
def test_csv_bad_lines_named(tmp_path: Path, text: str, line: int) -> None:
    with pytest.raises(InputError, match=f"line {line}") as e:
        static.read_csv(write(tmp_path, text), W, H)
    assert "users.csv" in str(e.value)


@pytest.mark.parametrize("row", ["3000.5,10", "-1,10", "10,3001"])
def test_csv_out_of_area(tmp_path: Path, row: str) -> None:
    with pytest.raises(InputError, match="line 2.*outside"):
        static.read_csv(write(tmp_path, f"1,1\n{row}\n"), W, H)


@pytest.mark.parametrize("row", ["nan,5", "5,NaN", "inf,5", "1,-inf"])
def test_csv_not_a_number_is_not_called_outside(tmp_path: Path, row: str) -> None:
    with pytest.raises(InputError, match="line 2.*not a finite position") as e:
        static.read_csv(write(tmp_path, f"1,1\n{row}\n"), W, H)
    assert "outside" not in str(e.value)


def test_csv_header_is_documented_in_help() -> None:
    from click.testing import CliRunner

    from zuav.cli import cli

    out = " ".join(CliRunner().invoke(cli, ["sim", "--help"]).output.split())
    assert "a first line 'x,y' is a header (or any columns among them x and y" in out


@pytest.mark.parametrize("text", ["", "x,y\n", "\n\n# nothing\n"])
def test_csv_empty(tmp_path: Path, text: str) -> None:
    with pytest.raises(InputError, match="no users"):
        static.read_csv(write(tmp_path, text), W, H)


def test_csv_missing(tmp_path: Path) -> None:
    with pytest.raises(InputError, match="does not exist"):
        static.read_csv(tmp_path / "nope.csv", W, H)


def test_build_user_source(tmp_path: Path) -> None:
    s = Settings()
    s.scenario.name = "clusters"
    s.scenario.users = 123
    src = build_user_source(s)
    assert isinstance(src, StaticUsers) and not src.dynamic
    u0 = src.reset(0)
    assert len(u0) == 123
    assert u0.ids.tolist() == list(range(123))
    assert np.array_equal(src.step().xy, u0.xy)  # static: the same every tick
    assert np.array_equal(src.reset(1).xy, u0.xy)  # and every episode
    assert np.array_equal(u0.xy, static.layout("clusters", 123, W, H, s.run.seed))
    s.scenario.name, s.scenario.users_file = "file", str(write(tmp_path, "5,6\n7,8\n"))
    assert build_user_source(s).reset(0).xy.tolist() == [[5, 6], [7, 8]]
    # The run seed picks the layout.
    s2 = Settings()
    s2.scenario.name, s2.scenario.users = "clusters", 123
    s2.run.seed = 1
    assert not np.array_equal(build_user_source(s2).reset(0).xy, u0.xy)
