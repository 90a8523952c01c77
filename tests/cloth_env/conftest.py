"""Fixtures of the environment tests: a small, fast cloth (9x9, 32x32 depth), its start states and a tiny
untrained estimator checkpoint built with the estimator's own API (no training, no shipped assets)."""

from __future__ import annotations

import os
from pathlib import Path

import numpy as np
import pytest

from cloth_env.sim.config import CameraConfig, ClothConfig, SceneConfig

SMALL_SCENE = SceneConfig(cloth=ClothConfig(grid_n=9), camera=CameraConfig(width=32, height=32))
"""9x9 vertices and 32x32 depth: the same task at about a tenth of the cost of the defaults."""
START_STATES = 4


@pytest.fixture(scope="session")
def env_files(tmp_path_factory) -> dict[str, Path]:
    """``{"start_states": .npy of (4, 81, 3) generator states, "checkpoint": tiny GAT .safetensors}``."""
    import torch

    from cloth_env.data.generator import GeneratorConfig
    from cloth_env.envs.start_states import StartStateSource
    from cloth_env.sim.simulator import ClothSim
    from estimator.network.checkpoint import save_checkpoint
    from estimator.network.config import preset_config
    from estimator.network.model import build_model

    root = tmp_path_factory.mktemp("env_files")
    previous = os.environ.get("CLOTHLIFT_CACHE_DIR")
    os.environ["CLOTHLIFT_CACHE_DIR"] = str(root / "cache")  # exercises the cache; never the user's
    try:
        pool = StartStateSource("cache", GeneratorConfig(scene=SMALL_SCENE), pool_size=START_STATES, pool_seed=0)
        sim = ClothSim(SMALL_SCENE)
        states = np.stack([pool.state(sim, i) for i in range(START_STATES)])
    finally:
        if previous is None:
            os.environ.pop("CLOTHLIFT_CACHE_DIR")
        else:
            os.environ["CLOTHLIFT_CACHE_DIR"] = previous
    np.save(root / "start_states.npy", states)
    torch.manual_seed(0)
    config = preset_config("tiny", grid_n=9, image_height=32, image_width=32, cloth_side=0.5, cloth_z0=0.004)
    model = build_model(config)
    with torch.no_grad():  # the untrained decoder outputs the flat template whatever the image: perturb it
        for p in model.parameters():
            p.add_(0.05 * torch.randn_like(p))
    from cloth_env.sim.camera import camera_model

    weights = save_checkpoint(root / "tiny", model, {"note": "untrained, perturbed, for tests",
                                                     "camera": camera_model(SMALL_SCENE.camera).to_dict()})
    return {"start_states": root / "start_states.npy", "checkpoint": weights, "cache": root / "cache"}


@pytest.fixture(scope="session")
def small_scene() -> SceneConfig:
    return SMALL_SCENE


@pytest.fixture(scope="session")
def small_kwargs(env_files):
    """``kwargs(obs_mode, action_mode, **overrides)``: fast `ClothLiftEnv` keyword arguments."""
    def kwargs(obs_mode: str = "mesh_estimated", action_mode: str = "pick_lift", **overrides) -> dict:
        return dict(obs_mode=obs_mode, action_mode=action_mode, scene=SMALL_SCENE,
                    start_states=str(env_files["start_states"]), checkpoint=str(env_files["checkpoint"]),
                    render_width=48, render_height=40, **overrides)
    return kwargs
