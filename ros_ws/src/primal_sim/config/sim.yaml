# sim_node parameters, with their defaults. Use with
#   sim_node --ros-args --params-file config/sim.yaml -p map_path:=maps/random-20-30.map
# (ros2 run primal_sim sim_node --ros-args --params-file $(ros2 pkg prefix primal_sim)/share/primal_sim/config/sim.yaml ...)
/**:
  ros__parameters:
    map_path: ""              # MovingAI .map or Nav2 map .yaml (required)
    resolution: 1.0           # metres per cell of a MovingAI map (a Nav2 map has its own)
    scen_path: ""             # MovingAI .scen to spawn robots from ...
    agents: 0                 # ... its first N agents; 0: all
    robot_id_prefix: robot_   # scen robots are <prefix><index>
    fleet_path: ""            # fleet YAML (robots: robot_id, kind, cell, goal) to spawn robots from
    seed: 0                   # seed of the order the moves of a step execute in
    step_resolution: random_order  # random_order (the paper's rule) or shield (one conflict-free joint move from every robot's move and distribution)
    guidance: ""              # the shield's ranking: congestion (distances weighted by the traffic so far) or none (true distance); empty: congestion in a lifelong run, else none
    step_timeout_s: 1.0       # longest wait for a step's moves; a missing move is STAY
    step_period_s: 0.0        # shortest time between two steps
    stale_after_missing: 3    # a robot whose planner sent no move this many steps in a row shows STALE until it answers; 0: never
    per_robot_moves: true     # take moves on each <robot_id>/move too; false: fleet/moves only (every planner batches), a subscription per robot saved
    wait_for_planners_s: 30.0 # longest wait for every robot's first move (state 0 is repeated meanwhile)
    wait_for_subscribers: ""  # comma-separated node names (e.g. fleet_viz) step 1 also waits for on fleet/state, within wait_for_planners_s
    max_steps: 256            # end the episode after this many steps (a lifelong run lasts lifelong_steps)
    stop_when_solved: true    # end the episode when every robot is on its goal (not in a lifelong run)
    tasks_path: ""            # lifelong task file (JSON): robots <robot_id_prefix><index> and their goal sequences, in place of scen_path/fleet_path
    lifelong: false           # lifelong run with drawn goals for the robots of scen_path/fleet_path
    lifelong_seed: 0          # seed of the drawn goals
    lifelong_steps: 0         # steps a lifelong run lasts; 0: the task file's max_steps, or 256 with drawn goals
    exit_when_done: true      # exit once the episode ended
    summary_path: ""          # episode summary JSON
    event_log_path: ""        # JSONL: one line per step and per fleet change
    physical_robots: ""       # comma-separated ids of spawned robots that are physical; step 1 waits for their agv_bridge
    physical_timeout_s: 10.0  # longest wait for a physical robot to arrive; then it is put back and held STALLED
    physical_stale_s: 3.0     # a bridged robot with no report for this long is held STALE
    rescue_timeout_s: 10.0    # robots under rescue go back to their planners after this long without a claim or move from the rescue planner; 0: never
    resume_from: ""           # event log of an earlier run: a restarted sim carries on from its last step
