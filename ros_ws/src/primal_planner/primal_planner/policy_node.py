"""What the planner nodes share: model parameters, the map, fleet state in, moves out (a GridMove per
robot, or one FleetMoves for all the node's robots)."""

from __future__ import annotations

from collections.abc import Collection

from nav_msgs.msg import OccupancyGrid
from nav_msgs.srv import GetMap
from rclpy.node import Node

from primal.errors import InputError
from primal.fleet import RESCUE, STEP_RESOLUTIONS, FleetTable, check_robot_id
from primal.policy.fleet_decider import Decision, DistanceDecider, FleetDecider, SharedDecider
from primal_msgs.msg import FleetMoves, FleetState, GridMove
from primal_ros.interface import (
    FRAME_ID,
    GET_MAP_SERVICE,
    MAP_QOS,
    MAP_TOPIC,
    MOVE_PUB_EVENTS,
    MOVE_QOS,
    MOVES_TOPIC,
    STATE_QOS,
    STATE_TOPIC,
    fleet_moves_msg,
    fleet_table,
    move_topic,
    received_map,
    received_robots,
)
from primal_ros.parameters import PLANNERS, declare

# Each model file's network, loaded once per process: the nodes of a planner_container share it (each node
# keeps its own PolicyRunner, so its own robots' LSTM state).
_networks: dict[str, tuple] = {}


# The deciders the nodes of a planner_container share, by the parameters that shape a decision.
_deciders: dict[tuple, SharedDecider] = {}


def shared_model(path: str):
    """(network, metadata) of a model file, loaded on its first use in this process."""
    from primal.policy.model_io import load_model

    if path not in _networks:
        _networks[path] = load_model(path)
    return _networks[path]


# Every node of a planner_container takes each fleet state: its robots are read once per process rather than
# once per node (measured: reading 128 robots costs about 1 ms, so 128 nodes paid 128 ms a step).  Kept with
# the content it was read from, so any other state is read afresh.
_last_state: tuple[list, FleetTable] | None = None


def shared_robots(node: Node, msg: FleetState) -> FleetTable | None:
    """The robots of ``msg`` (:func:`received_robots` as a table), or the same table another node of this
    process got for a state equal to it."""
    global _last_state
    content = [getattr(msg, f) for f in msg.get_fields_and_field_types() if f != "header"]
    if _last_state is not None and _last_state[0] == content:
        return _last_state[1]
    robots = received_robots(node, msg, fleet_table)
    _last_state = None if robots is None else (content, robots)
    return robots


def robot_id_list(value, expected: str) -> list[str]:
    """A ``robot_ids`` parameter as a list: a list of strings, or one comma-separated string."""
    if isinstance(value, str):
        value = [v.strip() for v in value.split(",") if v.strip()]
    if not isinstance(value, (list, tuple)) or not value or not all(isinstance(v, str) for v in value):
        raise InputError("robot_ids", f"must be {expected}, got {value!r}")
    return list(value)


def distinct_robot_ids(ids: list[str]) -> list[str]:
    """``ids`` once each, every one a valid robot id (else InputError)."""
    if len(set(ids)) != len(ids):
        raise InputError("robot_ids", "lists a robot twice")
    return [check_robot_id(rid) for rid in ids]


def move_msg(decision: Decision, stamp, source: str = "primal") -> GridMove:
    msg = GridMove()
    msg.header.stamp = stamp
    msg.header.frame_id = FRAME_ID
    msg.robot_id = decision.robot_id
    msg.step = int(decision.step)
    msg.action = int(decision.action)
    msg.probabilities = [float(p) for p in decision.probabilities]
    msg.source = source
    return msg


class PolicyPlannerNode(Node):
    """Runs the policy on every FleetState for the robots :meth:`controlled` names."""

    def __init__(self, node_name: str, parameters: dict, share_decisions: bool = False, **kwargs):
        """``parameters``: the node's table (primal_ros.parameters), the policy's and its robots' parameters.
        ``share_decisions``: decide with the other such nodes of this process that have the same model and
        decision parameters, in one network call a step (:class:`SharedDecider`)."""
        super().__init__(node_name, **kwargs)
        # Declared before the model loads, so a bad robot parameter fails fast.
        self.p = declare(self, parameters)
        self._move_publishers: dict[str, object] = {}
        self._moves_publisher = None  # fleet/moves, for a node that batches its robots' moves
        self.setup_robots()
        if self.p["step_resolution"] not in STEP_RESOLUTIONS:
            raise InputError(
                "step_resolution", f"must be one of {', '.join(STEP_RESOLUTIONS)}, got {self.p['step_resolution']!r}"
            )
        if self.p["planner"] not in PLANNERS:
            raise InputError("planner", f"must be one of {', '.join(PLANNERS)}, got {self.p['planner']!r}")
        self.source = self.p["planner"]  # the moves' GridMove.source
        if share_decisions:
            key = tuple(
                self.p[k] for k in ("planner", "model_path", "decision_mode", "seed", "distance_cap", "step_resolution")
            )
            if key not in _deciders:
                _deciders[key] = SharedDecider(self._make_decider())
            self.decider = _deciders[key]
            self.decider.members.update(self.controlled(FleetTable.of([])))
        else:
            self.decider = self._make_decider()
        self._last_step: int | None = None  # the last fleet step decided
        self._pending: FleetState | None = None  # a state that came before the map
        # Moves held until their topic is matched with the sim: a volatile message sent before that is lost.
        self._outbox: dict[object, GridMove | FleetMoves] = {}  # publisher -> its message
        self._outbox_timer = self.create_timer(0.01, self._flush_outbox)
        self._outbox_timer.cancel()
        self.create_subscription(OccupancyGrid, MAP_TOPIC, self.on_map, MAP_QOS)
        self.create_subscription(FleetState, STATE_TOPIC, self.on_state, STATE_QOS)
        # A latched map can still fail to arrive (measured: 1 planner in 32); without one the planner is
        # silent and its robot only ever stays, so it asks the sim again.
        self._map_client = self.create_client(GetMap, GET_MAP_SERVICE)
        self._map_request = None  # the GetMap call under way
        self._map_waited = 0.0
        if self.p["map_request_s"]:
            self._map_timer = self.create_timer(self.p["map_request_s"], self._request_map)

    def _make_decider(self) -> FleetDecider | DistanceDecider:
        if self.p["planner"] == "pibt":
            self.get_logger().info("planner pibt: shortest-path moves, no model")
            return DistanceDecider()
        return FleetDecider(self._load_runner(), self.p["distance_cap"] or None, self.p["step_resolution"])

    def _load_runner(self):
        import torch

        from primal.policy.model_io import default_model_path
        from primal.policy.rollout import DECISION_MODES, PolicyRunner

        threads = self.p["torch_threads"]
        if threads:
            torch.set_num_threads(threads)
        path = self.p["model_path"] or str(default_model_path(shield=self.p["step_resolution"] == "shield"))
        net, meta = shared_model(path)
        mode = self.p["decision_mode"] or None  # None: the model's decision rule
        if mode is not None and mode not in DECISION_MODES:
            raise InputError("decision_mode", f"must be one of {DECISION_MODES}, got {mode!r}")
        runner = PolicyRunner(net, meta, mode, self.p["seed"])
        self.get_logger().info(f"model {path} ({runner.rule.mode})")
        return runner

    def setup_robots(self) -> None:
        """Check the parameters naming the robots (before the model loads)."""
        raise NotImplementedError

    def controlled(self, robots: FleetTable) -> Collection[str]:
        """The robot ids this node decides for, given the robots of the current state."""
        raise NotImplementedError

    def publisher(self, robot_id: str):
        pub = self._move_publishers.get(robot_id)
        if pub is None:
            pub = self._move_publishers[robot_id] = self.create_publisher(
                GridMove, move_topic(robot_id), MOVE_QOS, event_callbacks=MOVE_PUB_EVENTS
            )
        return pub

    def batch_moves(self) -> None:
        """Send every step's moves as one FleetMoves on fleet/moves from now on."""
        self._moves_publisher = self.create_publisher(FleetMoves, MOVES_TOPIC, MOVE_QOS)

    def drop_publishers(self, keep: Collection[str]) -> None:
        for rid in [r for r in self._move_publishers if r not in keep]:
            pub = self._move_publishers.pop(rid)
            self._outbox.pop(pub, None)
            self.destroy_publisher(pub)

    def _send(self, pub, msg) -> None:
        if pub.get_subscription_count() > 0:
            pub.publish(msg)
        else:
            self._outbox[pub] = msg
            if self._outbox_timer.is_canceled():
                self._outbox_timer.reset()

    def _flush_outbox(self) -> None:
        for pub, msg in list(self._outbox.items()):
            if pub.get_subscription_count() > 0:
                pub.publish(msg)
                del self._outbox[pub]
        if not self._outbox:
            self._outbox_timer.cancel()

    def _request_map(self) -> None:
        self._map_waited += self.p["map_request_s"]
        if self.decider.has_map:
            self._map_timer.cancel()
            return
        if self._map_request is not None:
            # An answer that did not come in a whole period is not coming (the sim died or restarted).
            self._map_client.remove_pending_request(self._map_request)
        waited = f"no map on {self.resolve_topic_name(MAP_TOPIC)} after {self._map_waited:g} s"
        if not self._map_client.service_is_ready():
            self._map_request = None
            self.get_logger().error(f"{waited}, and no {GET_MAP_SERVICE} to ask: no moves until a map comes")
            return
        self.get_logger().warning(f"{waited}: asking {GET_MAP_SERVICE}")
        self._map_request = self._map_client.call_async(GetMap.Request())
        self._map_request.add_done_callback(self._on_map_answer)

    def _on_map_answer(self, future) -> None:
        if future is self._map_request:
            self._map_request = None
        if future.result() is not None:
            self.on_map(future.result().map, GET_MAP_SERVICE)

    def on_map(self, msg: OccupancyGrid, source: str = MAP_TOPIC) -> None:
        grid = received_map(self, msg)
        if grid is None:
            return
        if self.decider.set_map(grid):
            self.get_logger().info(f"map {grid.shape[1]}x{grid.shape[0]} from {source}")
        if self._pending is not None:
            pending, self._pending = self._pending, None
            self.on_state(pending)

    def on_state(self, msg: FleetState) -> None:
        if not self.decider.has_map:
            self._pending = msg
            return
        robots = shared_robots(self, msg)
        if robots is None:
            return
        step = int(msg.step)
        if step == self._last_step:
            return  # decided already (the sim repeats state 0 until every robot has moved)
        self._last_step = step
        self._outbox.clear()  # held moves are for an older step
        # Robots the rescue planner commands in this state are its alone (primal.fleet.FleetSim.set_rescue);
        # leaving them out also drops their memory, so the policy restarts them from the zero state.
        rescued = {rid for rid, planner in zip(robots.robot_ids, robots.planners) if planner == RESCUE}
        controlled = [rid for rid in self.controlled(robots) if rid not in rescued]
        decisions, warnings = self.decider.decide_all(step, robots, controlled)
        for w in warnings:
            self.get_logger().warning(f"fleet state {msg.step}: {w}")
        if not len(decisions):
            return
        stamp = self.get_clock().now().to_msg()
        if self._moves_publisher is not None:
            batch = fleet_moves_msg(
                decisions.step, decisions.robot_ids, decisions.actions, decisions.probabilities, self.source, stamp
            )
            self._send(self._moves_publisher, batch)
        else:
            for d in decisions.as_list():
                self._send(self.publisher(d.robot_id), move_msg(d, stamp, self.source))
