# Run small-lifelong-v1: small-shield-v1's round-900 model (the shipped weights fine-tuned for crowds under
# the collision shield) fine-tuned further for lifelong operation, where a robot that arrives is handed
# its next goal (primal.lifelong). Same imitation of LaCAM on dense teams, but half of the DAgger prefixes
# are lifelong runs of the policy through the shield, and LaCAM then plans from where they left the team to
# the goals it holds then: states of a fleet that never settles, with few agents resting on goals.
seed: 22
init_from: models/training/small-shield-v1/snapshots/round-00900.safetensors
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
imitation_batch: 4
imitation_chunk: 32
imitation_rest_steps: 2
imitation_warmup_rounds: 20000  # every round waits for a demonstration: no RL rounds
expert: lacam
expert_time_limit: 3.0
episode_length: 256
update_every: 128
gamma: 0.95
learning_rate: 1.0e-4
lr_decay: 7.5e-5
grad_clip: 10.0
rounds: 20000
checkpoint_every: 50
keep_snapshots: true
eval_every: 0
dagger_probability: 0.8
dagger_max_prefix: 64
dagger_shield_patience: 8
dagger_lifelong: 0.5
demo_workers: 1
torch_threads: 1
