"""Lifelong operation: a new goal on every arrival, measured in throughput (goals reached per step)."""
