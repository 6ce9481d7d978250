"""The PRIMAL policy: network, model files, and running it in a world."""
