# The paper's training set-up (Section IV-B) with its full-size network.
# On 2 CPU cores this trains at about 140 samples/s: a reference, not what we ship.
seed: 0
net: {conv1: 128, conv2: 256, goal_features: 12, hidden: 512, lstm: 512, fov: 10, distance_scale: 1.0}
distance_cap: 75.0
num_envs: 3
num_agents: 8
sizes: [10, 40, 70]
size_weights: [2.0, 1.0, 1.0]
density_mode: 0.33
imitation_probability: 0.5
expert_epsilon: 2.0
expert_time_limit: 5.0
episode_length: 256
update_every: 128
gamma: 0.95
learning_rate: 2.0e-5
lr_decay: 5.0e-5
grad_clip: 1000.0
rounds: 100000
