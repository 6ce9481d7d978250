seed: 24
net:
  conv1: 32
  conv2: 64
  goal_features: 12
  hidden: 128
  lstm: 128
  fov: 10
  distance_scale: 20.0
  path_channel: true
distance_cap: 75.0
num_envs: 3
num_agents:
- 8
- 96
team_share_max: 0.3
sizes:
- 12
- 20
- 24
size_weights:
- 1.0
- 3.0
- 1.0
density_mode: 0.33
map_kinds:
- random
- maze
- warehouse
map_kind_weights:
- 0.4
- 0.4
- 0.2
imitation_probability: 1.0
imitation_batch: 8
imitation_chunk: 16
imitation_rest_steps: 2
imitation_warmup_rounds: 20000
expert: lns
expert_epsilon: 2.0
expert_time_limit: 1.0
episode_length: 256
update_every: 128
gamma: 0.95
rl_shield_patience: null
rl_lifelong: 0.0
rl_update_agents: 0
learning_rate: 5.0e-05
lr_decay: 7.5e-05
value_weight: 0.5
entropy_weight: 0.01
valid_weight: 0.5
blocking_weight: 0.5
imitation_valid_weight: 0.0
grad_clip: 10.0
rounds: 20000
checkpoint_every: 25
keep_snapshots: true
eval_every: 0
eval_instances: 20
eval_cells:
- - 10
  - 0.3
  - 4
- - 10
  - 0.3
  - 8
- - 20
  - 0.3
  - 8
- - 40
  - 0.1
  - 32
demo_dirs: []
dagger_probability: 1.0
dagger_max_prefix: 64
dagger_shield_patience: 8
dagger_lifelong: 0.8
demo_workers: 1
torch_threads: 1
init_from: models/primal.safetensors
