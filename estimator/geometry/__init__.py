"""Geometry both packages share, numpy only: the template grid and its symmetries (`grid`) and the pinhole
camera model (`camera`).
"""
