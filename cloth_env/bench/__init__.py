"""Benchmarks of the simulation side: physics, rendering and generation (`sim`) and environment steps (`env`).
"""
