"""``rescue_planner``: finishes what PRIMAL cannot, a ROS adapter over :class:`primal.fleet_rescue.FleetRescuer`.

Subscribes ``map`` and ``fleet/state``.  When the fleet stalls (no new robot
on its goal for ``stall_steps`` steps, or ``cap_margin`` steps before
``max_steps``) it plans the rest with LaCAM from the current state, claims
the planned robots on ``fleet/rescue`` (the sim applies the claim to the next
step: those robots then show planner ``"rescue"`` and their planners stay
silent), and from the first state that shows them so, sends their moves
for step k + 1 after state k on ``fleet/moves``, one message (source ``"rescue"``),
re-planning when the fleet drifts from the plan; at the plan's end it hands
them back.  It sends nothing while the fleet makes progress.  Physical, lost
and stale robots are obstacles to the plan, never commanded.  A separate node
rather than part of the sim: the sim stays the only authority (it still
checks and executes every move) and a scene runs with or without it: should it
die or hang mid-plan, the sim hands its robots back after ``rescue_timeout_s``.

    ros2 run primal_planner rescue_planner --ros-args -p stall_steps:=16 -p max_steps:=256
"""

from __future__ import annotations

import sys

from nav_msgs.msg import OccupancyGrid
from rclpy.node import Node

from primal.fleet import RESCUE
from primal.fleet_rescue import Claim, FleetRescuer
from primal_msgs.msg import FleetMoves, FleetRescue, FleetState
from primal_ros.interface import (
    FRAME_ID,
    MAP_QOS,
    MAP_TOPIC,
    MOVE_QOS,
    MOVES_TOPIC,
    RESCUE_TOPIC,
    STATE_QOS,
    STATE_TOPIC,
    fleet_moves_msg,
    received_map,
    received_robots,
    run_node,
)
from primal_ros.parameters import RESCUE_PLANNER, declare

# Held messages are retried this often while their topic is not matched with the sim yet.
OUTBOX_S = 0.01


class RescueNode(Node):
    def __init__(self, **kwargs):
        super().__init__("rescue_planner", **kwargs)
        self.p = declare(self, RESCUE_PLANNER)
        self.rescuer: FleetRescuer | None = None
        self._pending: FleetState | None = None
        self._last_step: int | None = None
        self._outbox: list = []  # (publisher, message) not sent yet: a volatile message before matching is lost
        self.claim_pub = self.create_publisher(FleetRescue, RESCUE_TOPIC, STATE_QOS)
        self.moves_pub = self.create_publisher(FleetMoves, MOVES_TOPIC, MOVE_QOS)
        self._timer = self.create_timer(OUTBOX_S, self._flush)
        self._timer.cancel()
        self.create_subscription(OccupancyGrid, MAP_TOPIC, self.on_map, MAP_QOS)
        self.create_subscription(FleetState, STATE_TOPIC, self.on_state, STATE_QOS)
        self.get_logger().info(
            f"rescue after {self.p['stall_steps']} steps without progress"
            + (
                f" to a robot's current goal (lifelong), for {self.p['stall_steps'] // 2} steps at a time"
                if self.p["lifelong"]
                else f" or from step {self.p['max_steps'] - self.p['cap_margin']}"
                if self.p["max_steps"]
                else ""
            )
        )

    def on_map(self, msg: OccupancyGrid) -> None:
        grid = received_map(self, msg)
        if grid is None:
            return
        if self.rescuer is None or self.rescuer.grid.shape != grid.shape or (self.rescuer.grid != grid).any():
            self.rescuer = FleetRescuer(
                grid,
                self.p["stall_steps"],
                self.p["max_steps"],
                self.p["cap_margin"],
                self.p["time_limit_s"],
                self.p["seed"],
                self.p["lifelong"],
            )
        if self._pending is not None:
            pending, self._pending = self._pending, None
            self.on_state(pending)

    def on_state(self, msg: FleetState) -> None:
        if self.rescuer is None:
            self._pending = msg
            return
        step = int(msg.step)
        if step == self._last_step:
            return  # state 0 is repeated until every robot moved
        self._last_step = step
        # Held moves are for an older step; a held claim still stands.
        self._outbox = [(pub, m) for pub, m in self._outbox if pub is self.claim_pub]
        robots = received_robots(self, msg)
        if robots is None:
            return
        out = self.rescuer.on_state(step, robots)
        if out.failed:
            self.get_logger().warning(f"state {step}: no rescue plan ({out.failed})")
        if out.claim is not None:
            self._claim(out.claim)
        if out.moves:
            stamp = self.get_clock().now().to_msg()
            moves = fleet_moves_msg(step + 1, out.moves.keys(), out.moves.values(), None, RESCUE, stamp)
            self._send(self.moves_pub, moves)

    def _claim(self, claim: Claim) -> None:
        msg = FleetRescue(
            step=claim.step,
            robot_ids=list(claim.robot_ids),
            reason=claim.reason,
            planned_steps=claim.planned_steps,
            runtime_s=float(claim.runtime_s),
        )
        msg.header.stamp, msg.header.frame_id = self.get_clock().now().to_msg(), FRAME_ID
        self._send(self.claim_pub, msg)
        if claim.robot_ids:
            self.get_logger().info(
                f"state {claim.step}: rescue ({claim.reason}) of {len(claim.robot_ids)} robots, "
                f"{claim.planned_steps} planned steps in {claim.runtime_s:.3f} s"
            )
        else:
            self.get_logger().info(f"state {claim.step}: robots handed back ({claim.reason})")

    def _send(self, pub, msg) -> None:
        if pub.get_subscription_count() > 0:
            pub.publish(msg)
        else:
            self._outbox.append((pub, msg))
            if self._timer.is_canceled():
                self._timer.reset()

    def _flush(self) -> None:
        held, self._outbox = self._outbox, []
        for pub, msg in held:
            self._send(pub, msg)
        if not self._outbox:
            self._timer.cancel()


def main(args=None) -> int:
    return run_node(RescueNode, "rescue_planner", args)


if __name__ == "__main__":
    sys.exit(main())
