# fleet_planner_node parameters, with their defaults. Use with
#   fleet_planner_node --ros-args --params-file config/fleet_planner.yaml
/**:
  ros__parameters:
    robot_ids: all        # every robot in fleet/state, following joins and leaves; or a list: [robot_0, robot_1]
    batched_moves: true   # one FleetMoves a step on fleet/moves for all its robots; false: a GridMove on each <robot_id>/move
    model_path: ""        # model file (.safetensors); empty: the shipped model (models/primal.safetensors or $PRIMAL_MODEL;
                          # models/primal-shield.safetensors with step_resolution shield)
    distance_cap: 0.0     # goal distance cap of the observation; 0: the model's
    decision_mode: ""     # greedy or sample; empty: the model's metadata, else greedy
    seed: 0               # seed of sampled decisions (drawn per robot and step, as planner_node does)
    torch_threads: 1      # torch CPU threads; 0: torch's default
    map_request_s: 5.0    # no map on the latched topic this long after start: ask fleet/get_map, and again as often; 0: never
