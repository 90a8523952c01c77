"""clothlift's simulation side, in the order data flows: `sim` (the MuJoCo flex cloth scene, simulator and
headless depth camera), `data` (the random pick-lift-drag-release generator, rollout collection, dataset
stats), `envs` (the gymnasium environments and their policies) and `bench`.

Importing the package only registers the environments with gymnasium (no MuJoCo import):

    import gymnasium, cloth_env
    env = gymnasium.make("ClothLift-v0")             # or gymnasium.make("cloth_env:ClothLift-v0")
"""

from __future__ import annotations

from gymnasium.envs.registration import register, registry

ENV_IDS = ("ClothLift-v0",)

if "ClothLift-v0" not in registry:
    # pick_lift episodes end after max_attempts (3) steps by themselves; 200 is the picker-mode horizon
    register(id="ClothLift-v0", entry_point="cloth_env.envs.cloth_lift:ClothLiftEnv", max_episode_steps=200)
