"""PRIMAL fleet core: everything that does not need ROS.

The training environment, the command-line tools and the ROS nodes all import
this package, so the rules a policy learned under are the rules the fleet runs
under.
"""

__version__ = "0.1.0"
