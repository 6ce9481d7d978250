"""MovingAI .map/.scen reading and writing, the y flip, and clear errors for bad files."""

import numpy as np
import pytest

from primal.errors import InputError
from primal.grid import movingai_to_world, world_to_movingai
from primal.movingai import format_map, read_map, read_scen, write_map, write_scen

MAP = "type octile\nheight 3\nwidth 4\nmap\n@...\n..T.\n....\n"


def write(tmp_path, name, text):
    p = tmp_path / name
    p.write_text(text)
    return p


def test_flip_is_its_own_inverse_and_matches_file_rows():
    assert movingai_to_world((1, 0), 3) == (1, 2)  # top line is the highest world y
    assert world_to_movingai(movingai_to_world((3, 1), 7), 7) == (3, 1)


def test_read_map_world_frame(tmp_path):
    grid = read_map(write(tmp_path, "a.map", MAP))
    assert grid.shape == (3, 4)
    assert grid[2, 0]  # '@' on the top line is world y = 2
    assert grid[1, 2]  # 'T' is blocked
    assert grid.sum() == 2
    assert format_map(grid) == MAP.replace("T", "@")  # written maps use "@" for every obstacle


def test_map_round_trip(tmp_path):
    rng = np.random.default_rng(0)
    grid = rng.random((7, 9)) < 0.3
    write_map(tmp_path / "r.map", grid)
    np.testing.assert_array_equal(read_map(tmp_path / "r.map"), grid)


def test_scen_round_trip_and_flip(tmp_path):
    grid = read_map(write(tmp_path, "a.map", MAP))
    write_scen(tmp_path / "a.scen", "a.map", grid, [(1, 2), (3, 0)], [(0, 0), (3, 2)])
    text = (tmp_path / "a.scen").read_text().splitlines()
    assert text[1].split("\t")[4:8] == ["1", "0", "0", "2"]  # world (1, 2) is file (1, 0)
    agents = read_scen(tmp_path / "a.scen", grid)
    assert [(a.start, a.goal) for a in agents] == [((1, 2), (0, 0)), ((3, 0), (3, 2))]
    assert [a.start for a in read_scen(tmp_path / "a.scen", grid, agents=1)] == [(1, 2)]


@pytest.mark.parametrize(
    "text, where, what",
    [
        ("type octile\nheight 3\nwidth 4\nmap\n....\n...\n....\n", "bad.map:6", "row has 3 cells"),
        ("type octile\nheight 3\nwidth 4\nmap\n....\n..x.\n....\n", "bad.map:6", "unknown map character 'x'"),
        ("type octile\nheight 4\nwidth 4\nmap\n....\n....\n....\n", "bad.map", "height 4 but 3 rows"),
        ("type octile\nwidth 4\nmap\n....\n", "bad.map", "lacks 'height'"),
        ("hello\n", "bad.map:1", "bad header line"),
        ("type octile\nheight 1\nwidth 1\n", "bad.map", "no 'map' line"),
    ],
)
def test_bad_maps_name_file_and_line(tmp_path, text, where, what):
    with pytest.raises(InputError) as e:
        read_map(write(tmp_path, "bad.map", text))
    assert str(e.value).startswith(str(tmp_path / where) + ":") or str(e.value).startswith(str(tmp_path / where))
    assert what in str(e.value)
    assert "\n" not in str(e.value)


def scen_line(sx, sy, gx, gy, w=4, h=3):
    return f"0\ta.map\t{w}\t{h}\t{sx}\t{sy}\t{gx}\t{gy}\t1.0"


@pytest.mark.parametrize(
    "lines, where, what",
    [
        ([scen_line(0, 0, 1, 1)], "s.scen:2", "start (0, 0) is on an obstacle"),
        ([scen_line(1, 0, 1, 1), scen_line(1, 0, 2, 2)], "s.scen:3", "start (1, 0) is also agent 0's start"),
        ([scen_line(1, 0, 1, 1), scen_line(2, 0, 1, 1)], "s.scen:3", "goal (1, 1) is also agent 0's goal"),
        ([scen_line(1, 0, 9, 1)], "s.scen:2", "outside the 4x3 map"),
        ([scen_line(1, 0, 1, 1, w=5)], "s.scen:2", "for a 5x3 map"),
        (["0\ta.map\t4\t3\t1\t0\t1"], "s.scen:2", "expected 9 fields"),
        (["0\ta.map\t4\t3\tx\t0\t1\t1\t1.0"], "s.scen:2", "must be integers"),
    ],
)
def test_bad_scens_name_file_and_line(tmp_path, lines, where, what):
    grid = read_map(write(tmp_path, "a.map", MAP))
    p = write(tmp_path, "s.scen", "version 1\n" + "\n".join(lines) + "\n")
    with pytest.raises(InputError) as e:
        read_scen(p, grid)
    assert str(e.value).startswith(str(tmp_path / where) + ":")
    assert what in str(e.value)


def test_more_agents_than_scen_holds(tmp_path):
    grid = read_map(write(tmp_path, "a.map", MAP))
    p = write(tmp_path, "s.scen", "version 1\n" + scen_line(1, 0, 1, 1) + "\n")
    with pytest.raises(InputError, match="3 agents asked for but the scenario holds 1"):
        read_scen(p, grid, agents=3)


def test_missing_files(tmp_path):
    with pytest.raises(InputError, match="no such file"):
        read_map(tmp_path / "nope.map")
    with pytest.raises(InputError, match="no such file"):
        read_scen(tmp_path / "nope.scen")
