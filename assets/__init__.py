"""Data installed as ``clothlift.assets``: the MJCF scene template and the shipped estimator checkpoints."""
