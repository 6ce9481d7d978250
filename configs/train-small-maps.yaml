# Run small-v5: small-v4's recipe, forked from its round 1300, with mazes and
# warehouses among the worlds (the rescue benchmark's weakest cells were mazes, which
# no earlier run had seen). A fifth of the worlds are mazes (corridors 1-2 wide, up to
# 30% of inner walls knocked out), a fifth warehouses (shelf blocks and aisles of
# drawn sizes, a free margin); the rest are the paper's random worlds.
seed: 5
init_from: models/training/small-v4/checkpoint.pt
net: {conv1: 32, conv2: 64, goal_features: 12, hidden: 128, lstm: 128, fov: 10, distance_scale: 20.0}
distance_cap: 75.0
num_envs: 3
num_agents: [4, 48]
team_share_max: 0.15
sizes: [10, 20, 40, 70]
size_weights: [2.0, 1.0, 1.0, 1.0]
density_mode: 0.33
map_kinds: [random, maze, warehouse]
map_kind_weights: [0.6, 0.2, 0.2]
imitation_probability: 0.5
imitation_batch: 4
imitation_chunk: 32
imitation_rest_steps: 2
imitation_warmup_rounds: 0
expert_epsilon: 2.0
expert_time_limit: 3.0
episode_length: 256
update_every: 128
gamma: 0.95
learning_rate: 5.0e-4
lr_decay: 7.5e-5
grad_clip: 10.0
rounds: 20000
checkpoint_every: 50
eval_every: 400
eval_instances: 20
eval_cells: [[10, 0.3, 8], [20, 0.3, 8], [20, 0.3, 16], [40, 0.1, 64]]
dagger_probability: 0.3
dagger_max_prefix: 64
demo_workers: 1
torch_threads: 1
