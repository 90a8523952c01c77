"""Training an estimator: the loop (`train`) and the run directory it resumes from (`run_dir`).
"""
