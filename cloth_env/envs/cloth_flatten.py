"""`ClothFlattenEnv` (``ClothFlatten-v0``): spread a crumpled cloth flat on the table."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from gymnasium.utils import EzPickle

from cloth_env.envs.actions import ActionMode, PickerConfig, PickPlaceConfig, make_action
from cloth_env.envs.base import ClothEnv
from clothlift.core.coverage import coverage_ratio


class ClothFlattenEnv(ClothEnv, EzPickle):
    """Flatten a crumpled cloth: maximise the table area it covers (SoftGym's ClothFlatten).

    ## Description
    A square cloth (0.5 m, 21x21 vertices) lies crumpled on the table (a generator start state, as in
    ``ClothLift-v0``). Pick-and-place actions spread it out. The score is its coverage
    (`clothlift.core.coverage`): the area of the union of the mesh's triangles projected on the table, on a
    5 mm raster, divided by the flat cloth's area on the same raster (1.0 flat, about 0.5 to 0.8 crumpled).
    Which part of the cloth lies where decides which pick spreads it, so a mesh state (``mesh_estimated``,
    ``mesh_true``) helps where a depth image only shows the heap's outline.

    ## Action Space
    ``action_mode="pick_place"`` (default): ``Box(-1, 1, (4,), float32)``, one pick-and-place per step
    (`cloth_env.envs.actions.PickPlace`), at most ``max_actions`` (10) per episode.

    | Num | Action                              | Min | Max | Unit                                  |
    |-----|-------------------------------------|-----|-----|---------------------------------------|
    | 0-1 | pick point x, y / ``pick_workspace``   | -1  | 1   | x = action * pick_workspace (m)    |
    | 2-3 | place point x, y / ``pick_workspace``  | -1  | 1   | x = action * pick_workspace (m)    |

    The top layer is grasped at the pick point (the nearest vertex within 3 cm that lies at most a cloth
    radius below the top-most one there), with its grid neighbours, lifted ``clearance`` (5 cm) above the
    cloth's highest point, carried to above the place point, lowered to
    ``place_height`` (3 cm) and released; the cloth settles for at most ``settle_max_time`` (1 s).

    ``action_mode="picker"``: ``Box(-1, 1, (4,), float32)``, a SoftGym-style picker (dx, dy, dz times
    ``picker_step``, grasp > 0 closes), as in ``ClothLift-v0``; its horizon is the registration's
    ``max_episode_steps`` (200).

    Out-of-range actions are clipped to [-1, 1] (``info["action_clipped"]``); NaN, infinite or wrongly
    shaped actions raise ``ValueError``.

    ## Observation Space
    As in ``ClothLift-v0`` (`cloth_env.envs.base.ObservationLayout`): the mesh (``mesh_estimated``,
    ``mesh_true``: 441 x 3 world-frame metres, row-major) or the scaled depth image (``depth``), then the
    gripper x, y, z and holding. In ``pick_place`` mode the gripper is open at its home ``(0, 0, 0.4)``.

    ## Rewards
    ``reward = reward_coverage``, the step's change of coverage (an episode's return is the final coverage
    minus the start's). ``info`` holds ``score`` and ``coverage`` (the coverage now), ``start_coverage``,
    ``normalized_performance`` (SoftGym's ``(c - c_0) / (1 - c_0)``, the denominator at least 0.05),
    ``is_success`` (coverage >= ``success_coverage``, 0.95), ``sim_unstable``, ``attempt`` (grasps so far),
    ``grasped_vertex`` and ``action_clipped``.

    ## Starting State
    A crumpled cloth at rest from the start-state source (``start_states``: the ``"cache"`` pool by
    default, ``"eval"`` for the shipped evaluation set), turned by a uniform yaw about its centroid.

    ## Episode End
    - Terminated: ``is_success``.
    - Truncated: after ``max_actions`` pick-and-places; by ``max_episode_steps`` (200) in ``picker`` mode;
      when the simulation becomes unstable (``info["sim_unstable"]``, reward 0, previous observation).

    ## Arguments
    The options every task shares (``obs_mode``, ``render_mode``, ``checkpoint``, ``scene``, ``start_states``, ...)
    are in `ClothEnv`'s table; the task's own:

    | Parameter            | Type        | Default          | Description                                         |
    |----------------------|-------------|------------------|-----------------------------------------------------|
    | ``action_mode``      | str or None | "pick_place"     | "pick_place" or "picker" (None: the default)        |
    | ``max_actions``      | int         | 10               | pick-and-places per episode                         |
    | ``pick_workspace``   | float       | 0.5              | pick and place points' range in x and y (m)         |
    | ``clearance``        | float       | 0.05             | carry height above the cloth's top (m)              |
    | ``place_height``     | float       | 0.03             | release height (m)                                  |
    | ``move_speed``       | float       | 1.0              | peak gripper speed (m/s)                            |
    | ``settle_max_time``  | float       | 1.0              | longest settling after a release (s)                |
    | ``success_coverage`` | float       | 0.95             | coverage of a success                               |
    | ``picker_step``      | float       | 0.02             | picker displacement per unit action (m)             |
    | ``picker_substeps``  | int         | 10               | physics steps per ``picker`` step                   |
    | ``picker_height``    | float       | 0.3              | highest picker position (m)                         |
    | ``grasp_reach``      | float       | 0.02             | picker grasps cloth at most this far below (m)      |

    ## Version History
    - v0: first version.
    """

    def __init__(self, *, action_mode: str | None = None, max_actions: int = 10, pick_workspace: float = 0.5,
                 clearance: float = 0.05, place_height: float = 0.03, move_speed: float = 1.0,
                 settle_max_time: float = 1.0, success_coverage: float = 0.95, picker_step: float = 0.02,
                 picker_substeps: int = 10, picker_height: float = 0.3, grasp_reach: float = 0.02, **kwargs: Any):
        arguments = {k: v for k, v in locals().items() if k not in ("self", "__class__", "kwargs")}
        EzPickle.__init__(self, **arguments, **kwargs)
        self._mode = self.check_action_mode(action_mode)
        if max_actions < 1 or not 0 < success_coverage <= 1.05:
            raise ValueError(f"need max_actions >= 1 and success_coverage in (0, 1.05], got {max_actions}, "
                             f"{success_coverage}")
        self._pick_workspace = float(pick_workspace)
        """The pick workspace of the 0.5 m cloth (m)."""
        self._place = PickPlaceConfig(clearance=clearance, place_height=place_height, move_speed=move_speed,
                                      settle_max_time=settle_max_time)
        self._picker = PickerConfig(picker_step, int(picker_substeps), height=picker_height, grasp_reach=grasp_reach)
        self.success_coverage = float(success_coverage)
        self.start_coverage = 0.0
        super().__init__(None, int(max_actions) if self._mode == "pick_place" else None, **kwargs)

    def build_action(self, scale: float) -> ActionMode:
        """``pick_place`` or ``picker`` with the pick workspace scaled."""
        workspace = self._pick_workspace * scale
        return make_action(self._mode, replace(self._place, pick_workspace=workspace),
                           replace(self._picker, pick_workspace=workspace))

    def score(self) -> float:
        """Coverage of the current state (1.0: flat)."""
        cloth = self.scene.cloth
        return coverage_ratio(self.sim.vertices(), cloth.grid_n, cloth.side)

    def is_success(self, score: float) -> bool:
        return score >= self.success_coverage

    def rewards(self, score: float, success: bool) -> dict[str, float]:
        return {"reward_coverage": float(score - self._last_score)}

    def task_info(self, score: float) -> dict[str, Any]:
        performance = (score - self.start_coverage) / max(1.0 - self.start_coverage, 0.05)
        return {"coverage": float(score), "start_coverage": self.start_coverage,
                "normalized_performance": float(performance)}

    def reset_task(self) -> None:
        self.start_coverage = self.score()
