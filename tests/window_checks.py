"""A windowed plan's executability, as the lifelong planners and the trainer's windowed expert make them."""

import numpy as np

from primal.grid import Cell
from primal.planners.pibt import leader_first_order


def check_window(grid: np.ndarray, configs: list[list[Cell]], starts: list[Cell]) -> None:
    """Every step: free cells, moves of one cell at most, no two agents on a cell, no swaps, no rotations."""
    assert configs[0] == [tuple(s) for s in starts]
    for before, after in zip(configs, configs[1:]):
        assert len(set(after)) == len(after), "two agents on one cell"
        for (x0, y0), (x1, y1) in zip(before, after):
            assert abs(x1 - x0) + abs(y1 - y0) <= 1 and not grid[y1, x1]
        moved = {(a, b) for a, b in zip(before, after) if a != b}
        assert not any((b, a) in moved for a, b in moved), "two agents swap cells"
        assert leader_first_order(before, after) is not None, "agents rotate"
