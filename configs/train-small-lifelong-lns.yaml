# Run small-lifelong-lns-v1: the shipped model (which `primal lifelong` runs) fine-tuned by imitating the
# lifelong planners' windowed MAPF-LNS, the planner that matches RHCR. Every demonstration starts where the
# policy, through the collision shield, left a team (most prefixes lifelong: a drawn goal on each arrival),
# and the LNS plans the team's next 16 steps to the goals it holds then, improved for a second: the policy
# is shown the moves of a fleet that never settles, by an expert that counts each arrival.
seed: 24
init_from: models/primal.safetensors
net: {conv1: 32, conv2: 64, goal_features: 12, hidden: 128, lstm: 128, fov: 10, distance_scale: 20.0, path_channel: true}
distance_cap: 75.0
num_envs: 3
num_agents: [8, 96]
team_share_max: 0.3
sizes: [12, 20, 24]
size_weights: [1.0, 3.0, 1.0]
density_mode: 0.33
map_kinds: [random, maze, warehouse]
map_kind_weights: [0.4, 0.4, 0.2]
imitation_probability: 1.0
imitation_batch: 8
imitation_chunk: 16
imitation_rest_steps: 2
imitation_warmup_rounds: 20000  # every round waits for a demonstration: no RL rounds
expert: lns
expert_time_limit: 1.0
episode_length: 256
update_every: 128
gamma: 0.95
learning_rate: 5.0e-5
lr_decay: 7.5e-5
grad_clip: 10.0
rounds: 20000
checkpoint_every: 25
keep_snapshots: true
eval_every: 0
dagger_probability: 1.0
dagger_max_prefix: 64
dagger_shield_patience: 8
dagger_lifelong: 0.8
demo_workers: 1
torch_threads: 1
