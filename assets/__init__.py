"""Data installed as ``clothlift.assets``: the MJCF scene template, the shipped estimator checkpoints and the
shipped evaluation start states of the tasks (``start_states/``, state stores)."""
