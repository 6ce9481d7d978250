"""Centralized multi-agent path planners (one module per planner).

Every planner has the signature ``plan(grid, starts, goals, time_limit, **opts)
-> PlanResult`` (see :mod:`primal.planners.base`), works on world-frame cells
``(x, y)`` of a ``grid[y, x]`` obstacle array, and ends with a plan, a timeout
or a proof that the instance has no solution.
"""
