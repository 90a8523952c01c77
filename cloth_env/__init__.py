"""clothlift's simulation side, in the order data flows: `sim` (the MuJoCo flex cloth scene, simulator and
headless depth camera), `data` (the random pick-lift-drag-release generator, rollout collection, dataset
stats), `envs` (the gymnasium environments and their policies) and `bench`.

Importing the package only registers the environments with gymnasium (no MuJoCo import):

    import gymnasium, cloth_env
    env = gymnasium.make("ClothLift-v0")             # or gymnasium.make("cloth_env:ClothLift-v0")
    env = gymnasium.make("ClothFlatten-v0")          # and "ClothFold-v0"
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

ENV_IDS = ("ClothLift-v0", "ClothFlatten-v0", "ClothFold-v0")
_ENTRY_POINTS = {"ClothLift-v0": "cloth_env.envs.cloth_lift:ClothLiftEnv",
                 "ClothFlatten-v0": "cloth_env.envs.cloth_flatten:ClothFlattenEnv",
                 "ClothFold-v0": "cloth_env.envs.cloth_fold:ClothFoldEnv"}

for _id, _entry in _ENTRY_POINTS.items():
    if _id not in registry:
        # pick_lift / pick_place episodes end after max_attempts / max_actions by themselves; 200 steps is the
        # picker-mode horizon
        register(id=_id, entry_point=_entry, max_episode_steps=200)
