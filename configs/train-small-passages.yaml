# Run small-v9: the shipped weights (small-v7's rounds 500-950 averaged) fine-tuned on small,
# dense worlds. The shipped policy fails 8 of 100 10x10 worlds at density 0.3 with 4 agents
# (CBS and ODrM* solve all 100; the paper: 99%): in each failure one agent never arrives, and in
# the one traced an agent resting on its goal in a 1-wide passage never steps aside.
# So: 10-worlds drawn 4x as often as each other side, and most demonstrations (DAgger) start
# where the policy, acting alone for up to 128 steps, left the agents, so the expert shows
# the way out of the policy's own jams. 20/40-worlds stay in the mix against forgetting.
seed: 9
init_from: models/training/small-v7/average-500-950.safetensors
net: {conv1: 32, conv2: 64, goal_features: 12, hidden: 128, lstm: 128, fov: 10, distance_scale: 20.0, path_channel: true}
distance_cap: 75.0
num_envs: 3
num_agents: [4, 64]
team_share_max: 0.15
sizes: [10, 20, 40]
size_weights: [4.0, 1.0, 1.0]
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
learning_rate: 1.0e-4
lr_decay: 7.5e-5
grad_clip: 10.0
rounds: 20000
checkpoint_every: 50
keep_snapshots: true
eval_every: 0
dagger_probability: 0.7
dagger_max_prefix: 128
demo_workers: 1
torch_threads: 1
