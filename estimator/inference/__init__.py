"""A trained checkpoint as a depth image -> cloth mesh function: `ClothStateEstimator` (`state_estimator`),
the depth-input contract (`depth_input`) and the optional fit of the mesh to the depth (`refine`).
"""
