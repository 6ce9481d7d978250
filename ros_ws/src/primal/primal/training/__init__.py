"""Training the PRIMAL policy: configuration, expert demonstrations, the RL + imitation loop."""
