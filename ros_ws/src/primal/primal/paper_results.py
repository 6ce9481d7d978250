"""The numbers to reproduce: success rates read off the PRIMAL paper's result plots (about +-3 points).

Keyed by (world side, obstacle density) then team size; values are fractions.
Source: ../shared/notes/primal-reference-facts.md (the authors' published plots).
"""

PRIMAL_SUCCESS = {
    (160, 0.0): {64: 1.00, 128: 1.00, 256: 1.00, 1024: 0.97},
    (80, 0.2): {64: 0.88, 128: 0.76, 256: 0.53, 512: 0.08},
    (40, 0.1): {64: 0.97, 128: 0.93, 256: 0.19, 512: 0.0},
    (20, 0.3): {4: 0.92, 8: 0.86, 16: 0.72, 32: 0.39, 64: 0.03},
    (10, 0.3): {4: 0.99, 8: 0.95, 16: 0.67, 32: 0.04},
}

ODRM10_SUCCESS = {
    (160, 0.0): {64: 1.00, 128: 0.0},
    (80, 0.2): {64: 1.00, 128: 1.00, 256: 1.00},
    (40, 0.1): {64: 1.00, 128: 1.00, 256: 0.88, 512: 0.0},
    (20, 0.3): {4: 1.00, 8: 1.00, 16: 1.00, 32: 1.00, 64: 0.41},
    (10, 0.3): {4: 1.00, 8: 1.00, 16: 0.93, 32: 0.36},
}

CBS_SUCCESS = {
    (160, 0.0): {64: 0.64},
    (40, 0.1): {32: 0.82},
}

# The paper's evaluation grid (Section V-A).
SIZES = (10, 20, 40, 80, 160)
DENSITIES = (0.0, 0.1, 0.2, 0.3)
MAX_AGENTS = {10: 32, 20: 128, 40: 1024, 80: 1024, 160: 1024}
TIMEOUTS_S = {"cbs": 300.0, "odrm": 60.0}


def team_sizes(world_size: int) -> list[int]:
    """4, 8, ..., up to the paper's cap for that world size."""
    out, n = [], 4
    while n <= MAX_AGENTS[world_size]:
        out.append(n)
        n *= 2
    return out
