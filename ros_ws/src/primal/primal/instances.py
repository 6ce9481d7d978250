"""Random MAPF instances: the paper's training distribution and fixed evaluation cells.

Every generator of worlds in the project (training, evaluation, benchmarks,
tests) goes through :func:`random_instance`, so "an agent in its goal's
connected region" means the same thing everywhere.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from .grid import Cell


@dataclass
class Instance:
    grid: np.ndarray  # bool [y, x], True = obstacle
    starts: list[Cell]
    goals: list[Cell]


def connected_components(grid: np.ndarray) -> np.ndarray:
    """Label 4-connected free regions: int array [y, x], -1 on obstacles."""
    h, w = grid.shape
    labels = np.full((h, w), -1, dtype=np.int64)
    free = ~grid
    label = 0
    for y0, x0 in zip(*np.nonzero(free)):
        if labels[y0, x0] >= 0:
            continue
        labels[y0, x0] = label
        stack = [(int(y0), int(x0))]
        while stack:
            y, x = stack.pop()
            for ny, nx in ((y + 1, x), (y - 1, x), (y, x + 1), (y, x - 1)):
                if 0 <= ny < h and 0 <= nx < w and free[ny, nx] and labels[ny, nx] < 0:
                    labels[ny, nx] = label
                    stack.append((ny, nx))
        label += 1
    return labels


def random_grid(rng: np.random.Generator, size: int, density: float) -> np.ndarray:
    """A ``size`` x ``size`` grid whose cells are obstacles with probability ``density``."""
    return rng.random((size, size)) < density


def place_agents(rng: np.random.Generator, grid: np.ndarray, num_agents: int) -> tuple[list[Cell], list[Cell]] | None:
    """Distinct starts and distinct goals, each agent's start and goal in one connected region.

    Returns None when the grid's free space cannot hold ``num_agents`` such pairs.
    """
    labels = connected_components(grid)
    free_y, free_x = np.nonzero(labels >= 0)
    if len(free_y) < num_agents:
        return None
    sizes = np.bincount(labels[free_y, free_x])
    # Start cells are drawn uniformly among cells whose region has room for a distinct goal.
    order = rng.permutation(len(free_y))
    starts: list[Cell] = []
    goals: list[Cell] = []
    used_goals: set[Cell] = set()
    goals_left = sizes.copy()
    region_cells: dict[int, np.ndarray] = {}
    for k in order:
        if len(starts) == num_agents:
            break
        y, x = int(free_y[k]), int(free_x[k])
        region = int(labels[y, x])
        if sizes[region] < 2 or goals_left[region] == 0:
            continue
        if region not in region_cells:
            ry, rx = np.nonzero(labels == region)
            region_cells[region] = np.stack([rx, ry], axis=1)
        cells = region_cells[region]
        for _ in range(64):
            gx, gy = (int(v) for v in cells[rng.integers(len(cells))])
            if (gx, gy) != (x, y) and (gx, gy) not in used_goals:
                break
        else:
            candidates = [tuple(map(int, c)) for c in cells if tuple(map(int, c)) not in used_goals and tuple(map(int, c)) != (x, y)]
            if not candidates:
                continue
            gx, gy = candidates[rng.integers(len(candidates))]
        starts.append((x, y))
        goals.append((gx, gy))
        used_goals.add((gx, gy))
        goals_left[region] -= 1
    if len(starts) < num_agents:
        return None
    return starts, goals


def random_instance(
    rng: np.random.Generator, size: int, density: float, num_agents: int, max_tries: int = 100
) -> Instance:
    """A random world of the given size and density with ``num_agents`` agents placed."""
    for _ in range(max_tries):
        grid = random_grid(rng, size, density)
        placed = place_agents(rng, grid, num_agents)
        if placed is not None:
            return Instance(grid, *placed)
    raise ValueError(f"could not place {num_agents} agents in a {size}x{size} world at density {density}")


@dataclass(frozen=True)
class TrainingDistribution:
    """The paper's environment sampling (Section IV-B1)."""

    sizes: tuple[int, ...] = (10, 40, 70)
    size_weights: tuple[float, ...] = (2.0, 1.0, 1.0)  # 10-worlds twice as likely
    density_low: float = 0.0
    density_mode: float = 0.33
    density_high: float = 0.5
    num_agents: int | tuple[int, int] = 8  # a fixed team size, or an inclusive (min, max) range
    # Most agents per free cell: caps a team drawn from a range, so a 10-world is not
    # handed a 40x40 world's crowd (None = no cap).
    team_share_max: float | None = None

    def sample(self, rng: np.random.Generator) -> Instance:
        p = np.asarray(self.size_weights, dtype=float)
        size = int(rng.choice(self.sizes, p=p / p.sum()))
        density = float(rng.triangular(self.density_low, self.density_mode, self.density_high))
        if isinstance(self.num_agents, int):
            return random_instance(rng, size, density, self.num_agents)
        low, high = self.num_agents
        for _ in range(100):
            grid = random_grid(rng, size, density)
            # Log-uniform: each doubling of the team is drawn as often (4-8 as often as 32-64).
            n = int(round(np.exp(rng.uniform(np.log(low), np.log(high + 1))) - 0.5))
            if self.team_share_max is not None:
                n = min(n, int(self.team_share_max * int((~grid).sum())))
            placed = place_agents(rng, grid, max(low, min(n, high)))
            if placed is not None:
                return Instance(grid, *placed)
        raise ValueError(f"could not place {low}-{high} agents in {size}x{size} worlds at density {density:.2f}")
