"""Evaluation: error metrics, references, speed-against-accuracy sweeps."""
