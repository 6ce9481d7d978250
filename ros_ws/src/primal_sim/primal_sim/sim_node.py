"""``sim_node``: the fleet authority on a grid map, a ROS adapter over :class:`primal.fleet.FleetSim`.

Publishes ``map`` (transient local: at start and after each ``fleet/load_map``; and serves it on
``fleet/get_map`` to a planner that missed it)
and ``fleet/state`` after every executed step (step 0: the starting cells); takes each robot's moves on
``<robot_id>/move``; serves ``fleet/add_robot``, ``fleet/remove_robot`` and
``fleet/set_goal``, and ``fleet/load_map`` (a new map mid-run: :meth:`SimNode.on_load_map`); takes the
rescue planner's claims on ``fleet/rescue``
(:meth:`primal.fleet.FleetSim.set_rescue`); robots under rescue whose
planner says nothing (no claim, no move) for ``rescue_timeout_s`` go back
to their own planners.  After state k it waits for every robot's move for step
k + 1 until ``step_timeout_s`` (a missing move is STAY), resolves the step
and publishes state k + 1.  Before step 1 it repeats state 0 until every
robot has answered or ``wait_for_planners_s`` passed, so planners that start
late miss nothing.  Ends when every robot is on its goal
(``stop_when_solved``) or after ``max_steps``, writing ``summary_path`` (JSON)
and ``event_log_path`` (JSONL, one line per step and per fleet change).

A lifelong run (``tasks_path``, a task file's robots and goal sequences; or
``lifelong``, goals drawn with ``lifelong_seed`` for the robots of scen_path
or fleet_path) hands every robot that arrives its next goal
(:meth:`primal.fleet.FleetSim.set_lifelong`) and ends after
``lifelong_steps``; ``fleet/append_goals`` appends to a robot's goal queue.
Under ``step_resolution: shield`` a lifelong run's shield ranks by congestion
guidance (:mod:`primal.guidance`) unless ``guidance`` says none.

Physical robots (kind physical) whose ``agv_bridge`` reports on
``<robot_id>/report`` confirm their moves: after resolving a step the sim
sends each such robot's executed move on ``<robot_id>/command`` and publishes
the next state only when every one of them reported arriving, at most
``physical_timeout_s``; one that did not arrive is put back on the cell it
left and held there STALLED (no robot may enter that cell during the step).
In a lifelong run such a robot's arrival counts once its move is settled, so
an undone move never takes back a counted goal.
A bridge reporting lost/stale/stalled, or silent for ``physical_stale_s``,
holds its robot as an obstacle until it reports the robot fine on its cell.

A sim restarted with ``resume_from`` (an earlier run's event log; it may be
its own ``event_log_path``, then appended to) carries on from the last step
that log holds, after one step in which no robot moves: the planners see
the step count go on and resume.  It resumes on the last map the log loaded
(``fleet/load_map``), if any, with the robots that map strands lost again.

    ros2 run primal_sim sim_node --ros-args -p map_path:=maps/a.map -p scen_path:=maps/a.scen -p agents:=8
"""

from __future__ import annotations

import json
import math
import os
import sys
import time

import numpy as np
import rclpy.logging
from nav_msgs.msg import OccupancyGrid
from nav_msgs.srv import GetMap
from rclpy.node import Node
from rclpy.task import Future

from primal.errors import InputError
from primal.files import write_atomic
from primal.fleet import (
    RESCUE,
    STEP_RESOLUTIONS,
    FleetSim,
    RobotKind,
    RobotSpec,
    RobotStatus,
    read_fleet_yaml,
    robots_from_scen,
    scen_robot_ids,
)
from primal.fleet_resume import fleet_at_end, last_process_seq, map_at_end
from primal.guidance import GUIDANCES
from primal.lifelong.tasks import DEFAULT_DRAWN_STEPS, DrawnGoals, GoalSequences, read_tasks
from primal.occupancy import load_map
from primal.step_clock import StepClock, Tick
from primal_msgs.msg import FleetMoves, FleetRescue, FleetState, GoalQueues, GridMove, ProcessEvent, RobotState
from primal_msgs.srv import AddRobot, AppendGoals, LoadMap, RemoveRobot, SetGoal
from primal_ros.interface import (
    ADD_ROBOT_SERVICE,
    APPEND_GOALS_SERVICE,
    GET_MAP_SERVICE,
    GOAL_QUEUES_QOS,
    GOAL_QUEUES_TOPIC,
    LOAD_MAP_SERVICE,
    MAP_QOS,
    MAP_TOPIC,
    MOVE_QOS,
    MOVE_SUB_EVENTS,
    MOVES_TOPIC,
    REMOVE_ROBOT_SERVICE,
    RESCUE_TOPIC,
    SET_GOAL_SERVICE,
    STATE_QOS,
    STATE_TOPIC,
    SUPERVISION_QOS,
    SUPERVISION_TOPIC,
    cell_of,
    command_topic,
    fleet_moves,
    fleet_state_msg,
    goal_queues_msg,
    grid_to_map_msg,
    move_topic,
    received_process_event,
    report_topic,
    run_node,
)
from primal_ros.parameters import SIM_NODE, declare

# The loop's clock: deadlines are checked this often (a complete step does not wait for it).
TICK_S = 0.01
# Refused moves and missing robots named in the log per tick; the rest are counted (all are in the event log).
REPORTED_PER_TICK = 5
# Refused moves are logged at most this often (a flood must not become a log flood).
REJECTED_REPORT_S = 1.0


def _write_json_atomic(path: str, doc: dict) -> None:
    with write_atomic(path) as tmp, open(tmp, "w", encoding="utf-8") as f:
        json.dump(doc, f, indent=2)
        f.write("\n")


class SimNode(Node):
    def __init__(self, **kwargs):
        super().__init__("sim_node", **kwargs)
        p = declare(self, SIM_NODE)
        self._check_parameters(p)
        self.params = p
        grid_map = load_map(p["map_path"], p["resolution"])
        self.sim = FleetSim(
            grid_map.grid,
            seed=p["seed"],
            step_resolution=p["step_resolution"],
            stale_after_missing=p["stale_after_missing"],
            guidance=self._guidance(p),
        )
        specs = []  # (spec, the file it came from)
        if p["scen_path"]:
            scen = robots_from_scen(p["scen_path"], grid_map.grid, p["agents"] or None, p["robot_id_prefix"])
            specs += [(s, p["scen_path"]) for s in scen]
        if p["fleet_path"]:
            specs += [(s, p["fleet_path"]) for s in read_fleet_yaml(p["fleet_path"])]
        tasks = read_tasks(p["tasks_path"], grid_map.grid) if p["tasks_path"] else None
        if tasks is not None:
            # Spawned on their starts with the start as goal: their first goals, which robots may share in
            # lifelong mode only, come with set_lifelong.
            ids = scen_robot_ids(len(tasks.starts), p["robot_id_prefix"])
            specs = [(RobotSpec(rid, cell, cell), p["tasks_path"]) for rid, cell in zip(ids, tasks.starts)]
        loaded = None  # (source, step, grid) of a map the resumed run had loaded mid-run
        if p["resume_from"]:
            # A restarted sim: the fleet as the last executed step left it, in place of scen/fleet files.
            step, resumed = fleet_at_end(p["resume_from"])
            specs = [(s, p["resume_from"]) for s in resumed]
            loaded = map_at_end(p["resume_from"])
            if loaded is not None:
                grid_map = self._resume_on_loaded_map(loaded, resumed)
            self.sim.step = step
        self._move_subs: dict[str, object] = {}
        self._physical_ids = [r for r in p["physical_robots"].replace(" ", "").split(",") if r]
        # Physical robots: their report subscription and command publisher, the last report's time (once
        # bridged) and the moves they are carrying out (robot id -> step).
        self._bridge_io: dict[str, tuple] = {}
        self._report_at: dict[str, float] = {}
        self._pending: dict[str, int] = {}
        self._reports: dict[str, RobotState] = {}
        self._physical_deadline = 0.0
        self._subscribers_matched = False
        for s, source in specs:
            try:
                kind = RobotKind.PHYSICAL if s.robot_id in self._physical_ids else s.kind
                self.sim.add_robot(s.robot_id, s.cell, s.goal, kind)
            except InputError as e:
                raise InputError(source, str(e)) from None
            self._subscribe(s.robot_id)
        if tasks is not None:
            self.sim.set_lifelong(GoalSequences(tasks.goals), p["lifelong_steps"] or tasks.max_steps)
        elif p["lifelong"]:
            starts = [self.sim.robots[rid].cell for rid in self.sim.robot_ids]
            try:
                drawn = DrawnGoals(grid_map.grid, starts, p["lifelong_seed"])
            except InputError as e:
                raise InputError("lifelong", str(e)) from None
            self.sim.set_lifelong(drawn, p["lifelong_steps"] or DEFAULT_DRAWN_STEPS)
        resuming_own_log = (
            p["resume_from"]
            and os.path.exists(p["event_log_path"])
            and os.path.samefile(p["resume_from"], p["event_log_path"])
        )
        self._events_file = (
            open(p["event_log_path"], "a" if resuming_own_log else "w", encoding="utf-8")
            if p["event_log_path"]
            else None
        )
        # The supervision's process events come again to a restarted sim (transient local): each is logged once.
        self._process_seq = last_process_seq(p["resume_from"]) if resuming_own_log else 0

        self.finished = Future()
        self.done_reason: str | None = None
        self._rejected: list[str] = []  # refused moves not yet logged (the first REPORTED_PER_TICK)
        self._rejected_more = 0  # and how many more
        self._rejected_reported_at = 0.0
        # From publishing state k (k >= 1) to the last expected move for k + 1, per step; and steps that timed out.
        self._latencies: list[float] = []
        self._timeouts = 0
        self._published_at = 0.0
        self._step_unpublished = False  # resolved, waiting for physical robots to arrive
        self._rescue_heard_at = 0.0  # the rescue planner's last accepted claim or move
        self.map_pub = self.create_publisher(OccupancyGrid, MAP_TOPIC, MAP_QOS)
        self.state_pub = self.create_publisher(FleetState, STATE_TOPIC, STATE_QOS)
        self.queues_pub = self.create_publisher(GoalQueues, GOAL_QUEUES_TOPIC, GOAL_QUEUES_QOS)
        self._queues_sent: dict | None = None  # the goal queues last published (lifelong runs)
        self.create_service(AddRobot, ADD_ROBOT_SERVICE, self.on_add_robot)
        self.create_subscription(FleetRescue, RESCUE_TOPIC, self.on_rescue, STATE_QOS)
        self.create_subscription(FleetMoves, MOVES_TOPIC, self.on_moves, MOVE_QOS)
        self.create_subscription(ProcessEvent, SUPERVISION_TOPIC, self.on_process_event, SUPERVISION_QOS)
        self.create_service(RemoveRobot, REMOVE_ROBOT_SERVICE, self.on_remove_robot)
        self.create_service(SetGoal, SET_GOAL_SERVICE, self.on_set_goal)
        self.create_service(LoadMap, LOAD_MAP_SERVICE, self.on_load_map)
        self.create_service(AppendGoals, APPEND_GOALS_SERVICE, self.on_append_goals)
        self.create_service(GetMap, GET_MAP_SERVICE, self.on_get_map)
        self._publish_map(grid_map)
        h, w = grid_map.grid.shape
        self.get_logger().info(f"map {p['map_path']} ({w}x{h}), {len(specs)} robots, seed {p['seed']}")
        if self.sim.lifelong is not None:
            goals = p["tasks_path"] if tasks is not None else f"goals drawn with seed {p['lifelong_seed']}"
            self.get_logger().info(f"lifelong run of {self.sim.lifelong_steps} steps, {goals}")

        self.sim.start()
        if loaded is not None:
            self.sim.set_map(grid_map.grid, loaded[0])
        if p["resume_from"]:
            # The planners decided the logged step already (and would not again): one step in which nobody
            # moves, then they carry on from its state.
            self.sim.advance()
        self._first_step = self.sim.step  # 0, or the step a resumed run carries on from
        self.step_clock = StepClock(p["step_timeout_s"], p["step_period_s"], p["wait_for_planners_s"])
        self._flush_events()  # before the state: see _end_step
        self._publish_state()
        if not self._check_done():
            self.create_timer(TICK_S, self._tick)

    def _resume_on_loaded_map(self, loaded, robots):
        """A run that had loaded another map (``fleet/load_map``) resumes on that map: the robots go on an
        open grid first (a map-lost robot's cell may be off the map), and the map is set once the fleet
        started, which holds them lost again."""
        source, at_step, grid = loaded
        grid_map = load_map(source, self.params["resolution"])  # for its resolution and origin
        if grid_map.grid.shape != grid.shape or not (grid_map.grid == grid).all():
            raise InputError(
                self.params["resume_from"], f"the map loaded at step {at_step}, {source}, has changed since"
            )
        cells = [c for r in robots for c in (r.cell, r.goal)]
        h, w = max([grid.shape[0]] + [c[1] + 1 for c in cells]), max([grid.shape[1]] + [c[0] + 1 for c in cells])
        self.sim = FleetSim(
            np.zeros((h, w), dtype=bool),
            seed=self.params["seed"],
            step_resolution=self.params["step_resolution"],
            guidance=self._guidance(self.params),
        )
        return grid_map

    @staticmethod
    def _guidance(p: dict) -> str:
        """The shield's ranking: the parameter, else congestion in a lifelong run (as ``primal lifelong``)."""
        return p["guidance"] or ("congestion" if p["tasks_path"] or p["lifelong"] else "none")

    @staticmethod
    def _check_parameters(p: dict) -> None:
        # Ranges are checked as the parameters are declared (primal_ros.parameters.SIM_NODE).
        if not p["map_path"]:
            raise InputError("map_path", "parameter is required (-p map_path:=<file.map or map.yaml>)")
        if p["agents"] and not p["scen_path"]:
            raise InputError("agents", "needs scen_path")
        if p["tasks_path"] and p["lifelong"]:
            raise InputError("lifelong", "drawn goals and tasks_path exclude each other")
        if p["tasks_path"] and (p["scen_path"] or p["fleet_path"]):
            raise InputError("tasks_path", "the task file gives the robots: not with scen_path or fleet_path")
        if p["lifelong"] and not (p["scen_path"] or p["fleet_path"]):
            raise InputError("lifelong", "needs the robots of scen_path or fleet_path (or tasks_path instead)")
        if (p["tasks_path"] or p["lifelong"]) and p["resume_from"]:
            # Not yet: a resumed run would need its goal sources' state (the draws made, the queues appended).
            raise InputError("resume_from", "not supported in a lifelong run (tasks_path or lifelong)")
        if p["step_resolution"] not in STEP_RESOLUTIONS:
            raise InputError(
                "step_resolution", f"must be one of {', '.join(STEP_RESOLUTIONS)}, got {p['step_resolution']!r}"
            )
        if p["guidance"] and p["guidance"] not in GUIDANCES:
            raise InputError("guidance", f"must be one of {', '.join(GUIDANCES)} or empty, got {p['guidance']!r}")

    # --- moves and steps ----------------------------------------------------------
    def _subscribe(self, robot_id: str) -> None:
        # Each subscription is an entity the executor walks on every wake-up (the 10 ms tick too): at 1024
        # robots about half a core (measured), which a fleet whose moves all come on fleet/moves need not pay.
        if self.params["per_robot_moves"]:
            self._move_subs[robot_id] = self.create_subscription(
                GridMove,
                move_topic(robot_id),
                lambda msg, rid=robot_id: self.on_move(rid, msg),
                MOVE_QOS,
                event_callbacks=MOVE_SUB_EVENTS,
            )
        if self.sim.robots[robot_id].kind == RobotKind.PHYSICAL:
            self._bridge_io[robot_id] = (
                self.create_subscription(
                    RobotState, report_topic(robot_id), lambda msg, rid=robot_id: self.on_report(rid, msg), MOVE_QOS
                ),
                self.create_publisher(GridMove, command_topic(robot_id), MOVE_QOS),
            )

    def _unsubscribe(self, robot_id: str) -> None:
        sub = self._move_subs.pop(robot_id, None)
        if sub is not None:
            self.destroy_subscription(sub)
        io = self._bridge_io.pop(robot_id, None)
        if io is not None:
            self.destroy_subscription(io[0])
            self.destroy_publisher(io[1])
        for d in (self._report_at, self._pending, self._reports):
            d.pop(robot_id, None)

    # --- physical robots ------------------------------------------------------------
    def on_report(self, robot_id: str, msg: RobotState) -> None:
        if self.done_reason is not None or robot_id not in self.sim.robots or msg.robot_id != robot_id:
            return
        if robot_id not in self._report_at:
            self.sim.set_confirms_moves(robot_id)
            self.get_logger().info(f"{robot_id}: its bridge reports (status {msg.status}, cell {cell_of(msg.cell)})")
        self._report_at[robot_id] = time.monotonic()
        self._reports[robot_id] = msg
        if robot_id in self._pending:
            self._tick()
        else:
            self._apply_report(robot_id, msg)

    def _apply_report(self, robot_id: str, msg: RobotState) -> None:
        """A report between moves: hold the robot on a bad one, release it on a good one on its cell.  A held
        robot reported fine on a cell next to its own (a bridge restarted after its robot made a move the sim
        undid) is placed there, if that cell is free, and released."""
        robot = self.sim.robots[robot_id]
        cell, reported = robot.cell, cell_of(msg.cell)
        if msg.status in (RobotStatus.LOST, RobotStatus.STALE, RobotStatus.STALLED):
            self.sim.hold(robot_id, msg.status, "reported by its bridge")
        elif reported == cell:
            self.sim.release(robot_id)
        elif robot.held is None:
            self.sim.hold(robot_id, RobotStatus.LOST, f"its bridge reports cell {reported}, the fleet has {cell}")
        else:
            try:
                self.sim.relocate(robot_id, reported, f"its bridge reports it on {reported}")
            except InputError as e:
                self.sim.hold(robot_id, RobotStatus.LOST, f"not placed on the reported cell: {e.what}")
                return
            self.get_logger().warning(f"{robot_id}: its bridge reports it on {reported}: placed there and released")

    def _check_physical(self, now: float) -> bool:
        """Settle the physical robots' moves of the last step; True once none is under way."""
        for rid, step in list(self._pending.items()):
            msg = self._reports.get(rid)
            if msg is not None and msg.last_update_step >= step:
                del self._pending[rid]
                if msg.status == RobotStatus.STALLED or cell_of(msg.cell) != self.sim.robots[rid].cell:
                    self.sim.undo_move(rid, f"its bridge reports status {msg.status} at {cell_of(msg.cell)}")
                    self.get_logger().warning(f"{rid} did not arrive: held stalled at {self.sim.robots[rid].cell}")
                else:
                    self.sim.confirm_move(rid)
            elif now > self._physical_deadline:
                del self._pending[rid]
                self.sim.undo_move(rid, f"no arrival within {self.params['physical_timeout_s']} s")
                self.get_logger().warning(f"{rid}: no arrival report: held stalled at {self.sim.robots[rid].cell}")
        if self._pending:
            return False
        # Not while the scene starts (planners loading torch can starve a bridge for seconds).
        for rid, at in self._report_at.items() if self.sim.step >= 1 else ():
            if now - at > self.params["physical_stale_s"]:
                self.sim.hold(rid, RobotStatus.STALE, f"no report for {self.params['physical_stale_s']} s")
        return True

    def _send_commands(self, event: dict) -> None:
        for r in event["robots"]:
            rid = r["robot_id"]
            if rid in self._report_at and r["executed"] != 0:
                self._bridge_io[rid][1].publish(
                    GridMove(robot_id=rid, step=event["step"], action=r["executed"], source="sim")
                )
                self._pending[rid] = event["step"]
        self._physical_deadline = time.monotonic() + self.params["physical_timeout_s"]

    def _bridges_missing(self) -> bool:
        return any(rid in self.sim.robots and rid not in self._report_at for rid in self._physical_ids)

    def _awaiting_subscribers(self) -> bool:
        """Whether a node of ``wait_for_subscribers`` is not matched on fleet/state yet; once all are, state 0
        goes out once more, ahead of state 1 on the same reliable publisher, so they have every state."""
        if self._subscribers_matched:
            return False
        wanted = {n.strip() for n in self.params["wait_for_subscribers"].split(",") if n.strip()}
        infos = self.get_subscriptions_info_by_topic(self.state_pub.topic_name)
        # The graph names the nodes; the publisher's own match count says they are matched with it too.
        if not wanted <= {i.node_name for i in infos} or self.state_pub.get_subscription_count() < len(infos):
            return True
        self._subscribers_matched = True
        if wanted:
            self._publish_state()
        return False

    def on_rescue(self, msg: FleetRescue) -> None:
        """The rescue planner takes robots over or hands them back (applied with the next step)."""
        if self.done_reason is not None:
            return
        try:
            self.sim.set_rescue(
                list(msg.robot_ids), int(msg.step), msg.reason, int(msg.planned_steps), float(msg.runtime_s)
            )
        except InputError as e:
            self.get_logger().warning(f"ignored a rescue claim: {e}")
            return
        self._rescue_heard_at = time.monotonic()
        ids = list(msg.robot_ids)
        self.get_logger().info(
            f"rescue ({msg.reason}, decided on state {msg.step}): "
            + (f"{len(ids)} robots from step {self.sim.step + 1}" if ids else "robots handed back")
        )
        self._flush_events()

    def on_move(self, topic_robot_id: str, msg: GridMove) -> None:
        if self.done_reason is not None:
            return
        if self._submit(msg.robot_id, msg.step, msg.action, msg.source, topic_robot_id, msg.probabilities):
            self._moves_arrived(msg.source)

    def on_moves(self, msg: FleetMoves) -> None:
        if self.done_reason is not None:
            return
        try:
            entries = fleet_moves(msg)
        except InputError as e:
            self._reject(str(e))
            return
        accepted = [self._submit(rid, msg.step, action, msg.source, None, probs) for rid, action, probs in entries]
        if any(accepted):
            self._moves_arrived(msg.source)

    def on_process_event(self, msg: ProcessEvent) -> None:
        """fleet_bringup saw a process exit, come back or be given up on: into the event log."""
        record = None if self.done_reason is not None else received_process_event(self, msg, self._process_seq)
        if record is None:
            return
        self._process_seq = record["seq"]
        self.sim.log_process_event(record)
        self._flush_events()

    def _submit(self, robot_id, step, action, source, topic_robot_id, probabilities) -> bool:
        try:
            self.sim.submit_move(
                robot_id,
                int(step),
                int(action),
                source,
                topic_robot_id=topic_robot_id,
                probabilities=probabilities,
            )
        except InputError as e:
            self._reject(str(e))
            return False
        return True

    def _reject(self, line: str) -> None:
        if len(self._rejected) < REPORTED_PER_TICK:
            self._rejected.append(line)
        else:
            self._rejected_more += 1

    def _moves_arrived(self, source: str) -> None:
        if source == RESCUE:
            self._rescue_heard_at = time.monotonic()
        if not self.sim.missing_count():
            if self.sim.step >= 1:
                self._latencies.append(time.perf_counter() - self._published_at)
            self._tick()

    def _report_rejected(self) -> None:
        # Logged from the loop, in a few lines: a flood of bad moves must not slow the fleet down.
        rejected, more, self._rejected, self._rejected_more = self._rejected, self._rejected_more, [], 0
        self._rejected_reported_at = time.monotonic()
        for line in rejected:
            self.get_logger().warning(f"ignored {line}")
        if more:
            self.get_logger().warning(f"ignored {more} more moves (see the event log)")

    def _tick(self) -> None:
        if self._rejected and time.monotonic() - self._rejected_reported_at >= REJECTED_REPORT_S:
            self._report_rejected()
        if self.done_reason is not None or not self.sim.robots:
            return
        now = self.step_clock.now()
        if self._bridge_io and not self._check_physical(now):
            return
        if self._step_unpublished:
            self._end_step()
            return
        missing = self.sim.missing_count() or (
            self.sim.step == self._first_step and (self._bridges_missing() or self._awaiting_subscribers())
        )
        silent = self._rescue_silent(now)
        # A silent rescue planner's robots send nothing: waiting for them alone until the deadline gains nothing.
        hurry = silent and set(self.sim.waiting_for()) <= self.sim.rescued
        verdict = self.step_clock.tick(now, bool(missing), self.sim.step == self._first_step, hurry)
        if verdict is not Tick.STEP:
            if verdict is Tick.REPEAT_STATE0:
                self._publish_state()
            return
        if missing:
            waiting = self.sim.waiting_for()
            self._timeouts += self.sim.step >= 1
            names = ", ".join(waiting[:REPORTED_PER_TICK]) + (
                f" and {len(waiting) - REPORTED_PER_TICK} more" if len(waiting) > REPORTED_PER_TICK else ""
            )
            if waiting and self.sim.step == self._first_step:
                # Said once: from here on each step waits out step_timeout_s for them.
                self.get_logger().warning(
                    f"step {self.sim.step + 1}: gave up waiting for the planners of {names} after "
                    f"{self.params['wait_for_planners_s']} s (wait_for_planners_s); they stay until those answer"
                )
            elif waiting:
                self.get_logger().warning(f"step {self.sim.step + 1}: no move from {names}; they stay")
        if silent:
            silent_s = now - self._rescue_heard_at
            ids = self.sim.hand_back_rescue("timeout", silent_s)
            self.get_logger().warning(
                f"step {self.sim.step + 1}: the rescue planner said nothing for "
                f"{silent_s:.1f} s: {len(ids)} robots back to their planners from step {self.sim.step + 2}"
            )
        for rid, robot in self.sim.robots.items():
            if robot.kind == RobotKind.PHYSICAL and rid not in self._report_at:
                self.sim.hold(rid, RobotStatus.STALE, "its bridge has not reported")
        event = self.sim.advance()
        if self._bridge_io:
            self._send_commands(event)
            if self._pending:
                self._step_unpublished = True
                return
        self._end_step()

    def _rescue_silent(self, now: float) -> bool:
        """Robots are under rescue and their planner said nothing for rescue_timeout_s."""
        timeout = self.params["rescue_timeout_s"]
        return bool(timeout and self.sim.rescued and now - self._rescue_heard_at > timeout)

    def _end_step(self) -> None:
        self._step_unpublished = False
        # The log first: a sim killed between the two resumes after the step its planners saw.  Killed after
        # publishing but before logging, it would resume by publishing that step's number again, for a
        # state the planners already decided (they stay silent, and the step waits out its timeout).
        self._flush_events()
        self._publish_state()
        self.step_clock.published()
        self._check_done()

    def _check_done(self) -> bool:
        if self.sim.lifelong is not None:
            if self.sim.lifelong_done():
                self.finish("lifelong_steps")
        elif self.params["stop_when_solved"] and self.sim.solved():
            self.finish("solved")
        elif self.sim.step >= self.params["max_steps"]:
            self.finish("max_steps")
        return self.done_reason is not None

    def _publish_state(self) -> None:
        stamp = self.get_clock().now().to_msg()
        self.state_pub.publish(fleet_state_msg(self.sim.step, self.sim.state(), stamp))
        self._published_at = time.perf_counter()
        self._publish_goal_queues(stamp)

    def _publish_goal_queues(self, stamp=None) -> None:
        """A lifelong run's queued goals, when they changed since they were last published."""
        if self.sim.lifelong is None:
            return
        limit = self.params["queue_preview"]
        queues = {rid: self.sim.goal_queue(rid, limit) for rid in self.sim.robot_ids}
        if queues != self._queues_sent:
            stamp = stamp if stamp is not None else self.get_clock().now().to_msg()
            self.queues_pub.publish(goal_queues_msg(self.sim.step, queues, stamp))
            self._queues_sent = queues

    def _flush_events(self) -> None:
        if self._step_unpublished and self.done_reason is None:
            return  # the step's record may still change (undo_move, confirm_move): it goes out with _end_step
        events = self.sim.pop_events()
        if self._events_file is not None and events:
            self._events_file.write("".join(json.dumps(e, separators=(",", ":")) + "\n" for e in events))
            self._events_file.flush()

    def finish(self, reason: str) -> None:
        """End the episode: write the summary and the rest of the event log (once)."""
        if self.done_reason is not None:
            return
        self.done_reason = reason
        self._report_rejected()
        self._flush_events()
        lat = sorted(self._latencies)
        latency = {"steps": len(lat), "timed_out_steps": self._timeouts}
        if lat:
            latency.update(
                median_ms=1e3 * lat[len(lat) // 2],
                p90_ms=1e3 * lat[math.ceil(0.9 * len(lat)) - 1],
                max_ms=1e3 * lat[-1],
            )
        summary = self.sim.summary(
            reason=reason, max_steps=self.params["max_steps"], map=self.params["map_path"], step_latency=latency
        )
        if self.params["summary_path"]:
            _write_json_atomic(self.params["summary_path"], summary)
        # After Ctrl-C the context is gone and the node's logger cannot reach rosout; the console still works.
        logger = self.get_logger() if self.context.ok() else rclpy.logging.get_logger(self.get_name())
        silent = summary["silent_robots"]
        for r in silent[:REPORTED_PER_TICK]:
            logger.warning(
                f"{r['robot_id']}: no move in {r['missing_moves']} steps (steps {r['first_missing_step']}-"
                f"{r['last_missing_step']})" + (": its planner never answered" if r["never_answered"] else "")
            )
        if len(silent) > REPORTED_PER_TICK:
            logger.warning(f"and {len(silent) - REPORTED_PER_TICK} more robots with missing moves (see the summary)")
        logger.info(
            f"episode ended ({reason}) after {summary['steps']} steps: "
            + (
                f"{summary['goals_reached']} goals reached, throughput {summary['throughput']:.3f}"
                if self.sim.lifelong is not None
                else f"{summary['on_goal']}/{summary['num_robots']} robots on goal"
            )
        )
        if self.params["exit_when_done"]:
            self.finished.set_result(reason)

    def on_exit(self) -> None:
        # Interrupted (Ctrl-C): what ran so far is still worth a summary.
        self.finish("interrupted")
        if self._events_file is not None:
            self._events_file.close()
            self._events_file = None

    # --- services -------------------------------------------------------------------
    def _answer(self, response, action, ok_message):
        if self.done_reason is not None:
            response.success, response.message = False, f"the episode is over ({self.done_reason})"
            return response
        try:
            action()
        except InputError as e:
            response.success, response.message = False, str(e)
            self.get_logger().warning(f"refused: {e}")
        else:
            response.success, response.message = True, ok_message()
            self.get_logger().info(response.message)
            self._publish_goal_queues()
        self._flush_events()
        return response

    def on_add_robot(self, request: AddRobot.Request, response: AddRobot.Response):
        def add():
            self.sim.add_robot(request.robot_id, cell_of(request.cell), cell_of(request.goal), request.kind)
            self._subscribe(request.robot_id)

        return self._answer(
            response,
            add,
            lambda: (
                f"added {request.robot_id} at {cell_of(request.cell)} with goal {cell_of(request.goal)}; "
                f"in the fleet state from step {self.sim.robots[request.robot_id].since_step}"
            ),
        )

    def on_remove_robot(self, request: RemoveRobot.Request, response: RemoveRobot.Response):
        def remove():
            self.sim.remove_robot(request.robot_id)
            self._unsubscribe(request.robot_id)

        return self._answer(response, remove, lambda: f"removed {request.robot_id}")

    def on_set_goal(self, request: SetGoal.Request, response: SetGoal.Response):
        return self._answer(
            response,
            lambda: self.sim.set_goal(request.robot_id, cell_of(request.goal)),
            lambda: f"{request.robot_id}'s goal is now {cell_of(request.goal)}",
        )

    def on_append_goals(self, request: AppendGoals.Request, response: AppendGoals.Response):
        """More goals for one robot's lifelong queue (all or none: a bad goal refuses the request)."""
        return self._answer(
            response,
            lambda: self.sim.append_goals(request.robot_id, [cell_of(g) for g in request.goals]),
            lambda: (
                f"{request.robot_id}: {len(request.goals)} goals appended; "
                f"goal {self.sim.robots[request.robot_id].goal}, queue {self.sim.goal_queue(request.robot_id)}"
            ),
        )

    def _publish_map(self, grid_map) -> None:
        self._map_msg = grid_to_map_msg(
            grid_map.grid, grid_map.resolution, grid_map.origin, self.get_clock().now().to_msg()
        )
        self.map_pub.publish(self._map_msg)

    def on_get_map(self, request: GetMap.Request, response: GetMap.Response):
        """The map once more, for a planner that missed the latched one (DDS lost it, or it joined while
        discovery was still settling); the planner asks after its ``map_request_s``."""
        response.map = self._map_msg
        self.get_logger().info(f"sent the map on {GET_MAP_SERVICE} (a node missed the latched one)")
        return response

    def on_load_map(self, request: LoadMap.Request, response: LoadMap.Response):
        """Replace the map mid-run: load ``map_url`` (as ``map_path``), republish ``map``, and hold the robots
        it strands LOST where they are (:meth:`primal.fleet.FleetSim.set_map`).

        Why a service on the sim, not a ``map`` subscription: the sim is this
        system's map server, the one publisher of ``map`` (transient local), and
        the authority on where robots may be.  Nav2's map_server changes its map
        the same way (its ``load_map`` service, then it republishes ``map``);
        a second publisher on ``map`` would leave a late joiner with two
        latched maps in no defined order, and the sim with no say over which
        map its planners use.
        """

        def load():
            grid_map = load_map(request.map_url, self.params["resolution"])
            lost = self.sim.set_map(grid_map.grid, request.map_url)
            self._publish_map(grid_map)
            for rid, reason in lost.items():
                self.get_logger().warning(f"{rid} is lost: {reason}; held where it is")

        h, w = self.sim.grid.shape
        return self._answer(
            response,
            load,
            lambda: (
                f"map {request.map_url} ({self.sim.grid.shape[1]}x{self.sim.grid.shape[0]}, was {w}x{h}) "
                f"from step {self.sim.step + 1}; robots lost: "
                + (", ".join(r for r in self.sim.robot_ids if self.sim.robots[r].held == RobotStatus.LOST) or "none")
            ),
        )


def main(args=None) -> int:
    return run_node(SimNode, "sim_node", args)


if __name__ == "__main__":
    sys.exit(main())
