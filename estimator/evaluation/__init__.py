"""Scoring an estimator: error `metrics`, `evaluate` on a dataset split (clean and occluded), the thesis'
`figures` and the `plotting` helpers they share.
"""
