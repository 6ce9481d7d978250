# planner_node parameters, with their defaults (robot_id has none: set it per robot). Use with
#   planner_node --ros-args --params-file config/planner.yaml -p robot_id:=robot_0
/**:
  ros__parameters:
    model_path: ""        # model file (.safetensors); empty: the shipped model (models/primal.safetensors or $PRIMAL_MODEL;
                          # models/primal-shield.safetensors with step_resolution shield)
    distance_cap: 0.0     # goal distance cap of the observation; 0: the model's
    decision_mode: ""     # greedy or sample; empty: the model's metadata, else greedy
    seed: 0               # seed of sampled decisions (drawn per robot and step, so every planner agrees)
    torch_threads: 1      # torch CPU threads; 0: torch's default
    map_request_s: 5.0    # no map on the latched topic this long after start: ask fleet/get_map, and again as often; 0: never
