"""Data production: the random pick-lift-drag-release `generator`, collection of environment rollouts
(`collect`), the process pool both run on (`shard_pool`), dataset `stats` and sample `figures`.
"""
