"""Robustness checks: random kills against the sweep checkpoints, random faults on the fake hardware path."""
