# Run small-shield-rl-rules-v1: the shield planners' model (round 600 of small-shield-rl-v1) fine-tuned on by
# the same reinforcement learning with the collision shield in the loop, now that the shield backs a top agent
# off a cell at most once in a while, steps an agent next to its goal onto it and makes a pushed agent give way.
# Those rules lifted plain PIBT past the model (docs/crowds.md): this run asks whether the policy, rewarded for
# what the present shield executes, can add to it again. Half of the RL worlds are lifelong; a third of the
# rounds still imitate LaCAM from shielded DAgger prefixes.
seed: 25
init_from: models/primal-shield.safetensors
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
imitation_probability: 0.33
imitation_batch: 4
imitation_chunk: 32
imitation_rest_steps: 2
expert: lacam
expert_time_limit: 3.0
episode_length: 128
update_every: 32
gamma: 0.95
rl_shield_patience: 8
rl_lifelong: 0.5
rl_update_agents: 64
learning_rate: 5.0e-5
lr_decay: 7.5e-5
grad_clip: 10.0
rounds: 20000
checkpoint_every: 25
keep_snapshots: true
eval_every: 0
dagger_probability: 0.7
dagger_max_prefix: 64
dagger_shield_patience: 8
demo_workers: 1
torch_threads: 1
