"""The simulated scene: its configuration (`config`), the MJCF model (`scene`), the MuJoCo flex cloth
simulator (`simulator`), the headless depth camera (`camera`) and the OpenGL backend choice (`gl_backend`).
"""
