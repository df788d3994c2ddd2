"""Evaluation package (train.evaluation)."""
