# What fits 2 CPU cores: the paper's recipe with a narrower network
# (conv 32/64, hidden 128, LSTM 128: 0.3 M parameters, ~11x faster to train),
# a larger learning rate, an imitation-only warm-up with many small updates,
# rest-on-goal labels trimmed, and DAgger-style demonstrations. Deviations
# from the paper are listed in models/MODEL_CARD.md with their measured effect.
# Run small-v3 (He-initialised convolutions, learning rate 5e-4): small-v2,
# trained at 1e-3 from torch's default initialisation, went blind to its view
# (health.csv); its config is kept in models/training/small-v2/config.yaml.
seed: 0
net: {conv1: 32, conv2: 64, goal_features: 12, hidden: 128, lstm: 128, fov: 10, distance_scale: 20.0}
distance_cap: 75.0
num_envs: 3
num_agents: 8
sizes: [10, 40, 70]
size_weights: [2.0, 1.0, 1.0]
density_mode: 0.33
imitation_probability: 0.5
imitation_batch: 4
imitation_chunk: 32
imitation_rest_steps: 2
imitation_warmup_rounds: 1200
expert_epsilon: 2.0
expert_time_limit: 2.0
episode_length: 256
update_every: 128
gamma: 0.95
learning_rate: 5.0e-4
lr_decay: 7.5e-5
grad_clip: 10.0
rounds: 20000
checkpoint_every: 50
eval_every: 300
eval_instances: 20
dagger_probability: 0.3
dagger_max_prefix: 64
demo_workers: 1
torch_threads: 1
