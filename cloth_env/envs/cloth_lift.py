"""`ClothLiftEnv` (``ClothLift-v0``): lift a crumpled cloth clear of the table under a height cap."""

from __future__ import annotations

from dataclasses import replace
from typing import Any

from gymnasium.utils import EzPickle

from cloth_env.envs.actions import ActionMode, PickerConfig, PickLift, PickLiftConfig, make_action
from cloth_env.envs.base import ClothEnv


class ClothLiftEnv(ClothEnv, EzPickle):
    """Lift the whole cloth off the table with one gripper whose height is capped.

    ## Description
    A square cloth (0.5 m, 21x21 vertices by default) lies crumpled on a table. One gripper may grasp it
    and lift it, but never above ``height_cap`` (0.40 m by default). A cloth hanging from one point needs
    a lift higher than its longest hanging length (0.35 m from the centre, 0.71 m from a corner), so under
    the cap only a grasp near the cloth's centre lifts all of it: the agent has to find the centre of a
    crumpled cloth, which a full mesh state (``mesh_estimated``, ``mesh_true``) tells it and a depth image
    hides. The cap was chosen by measurement (`cloth_env.envs.calibrate` over generator start states): at
    0.40 m one grasp of the true centre vertex lifts the whole cloth from every start state and one of a
    corner from a few per cent (heavily folded cloths); at 0.30 m the centre fails from some of them
    (``docs/results/calibrate_cap.json``).

    ## Action Space
    ``action_mode="pick_lift"`` (default): ``Box(-1, 1, (2,), float32)``, one grasp attempt per step.

    | Num | Action                              | Min | Max | Unit                                  |
    |-----|-------------------------------------|-----|-----|---------------------------------------|
    | 0   | pick point x / ``pick_workspace``   | -1  | 1   | x = action * pick_workspace (m)       |
    | 1   | pick point y / ``pick_workspace``   | -1  | 1   | y = action * pick_workspace (m)       |

    The gripper grasps the top-most vertex within ``cloth.grasp_radius`` (3 cm) of the pick point, or the
    horizontally nearest vertex when none is that close (as the generator does), with its 8 grid
    neighbours; lifts it straight up to ``height_cap`` on a smooth (minimum-jerk) profile peaking at
    ``lift_speed``; holds it until the swing settles (the lifted fraction unchanged for 0.05 s and no vertex
    faster than ``hold_speed_tol``, after ``hold_min_time`` and at most ``hold_max_time``) and scores it.
    After a success the cloth stays lifted (the episode ends). Otherwise the gripper lowers to
    ``release_height``, releases, and the cloth settles for at most ``settle_max_time``.

    The default ``lift_speed`` (2 m/s) is a fast lift: the score does not depend on it (a centre grasp
    succeeds as often at 0.5 as at 2 m/s; ``docs/results/calibrate_lift_speed.jsonl``), but while the
    gripper moves the free edges whip and edges stretch transiently (``docs/results.md``). Use
    ``lift_speed=0.5`` (the generator's speed, 2.2x slower) where the motion itself matters.

    ``action_mode="picker"``: ``Box(-1, 1, (4,), float32)``, a SoftGym-style picker with an action repeat.

    | Num | Action                   | Min | Max | Unit                                                   |
    |-----|--------------------------|-----|-----|--------------------------------------------------------|
    | 0-2 | picker dx, dy, dz        | -1  | 1   | displacement = action * picker_step (m) per step       |
    | 3   | grasp                    | -1  | 1   | > 0: close (grasp / keep holding); <= 0: open          |

    Each step first opens or closes the picker, then moves it in a straight line over ``picker_substeps``
    physics steps (0.05 s by default: at most 0.4 m/s). Closing grasps the top-most vertex within
    ``cloth.grasp_radius`` of the picker's xy if that vertex is at most ``grasp_reach`` below the picker
    (the picker snaps to it); otherwise nothing is held and the next closed step tries again. The picker
    stays inside ``|x|, |y| <= pick_workspace`` and ``0 <= z <= height_cap``.

    Out-of-range actions are clipped to [-1, 1] component-wise (``info["action_clipped"]`` says so); an
    action with NaN or infinite entries, or of the wrong shape, raises ``ValueError``.

    ## Observation Space
    One flat ``Box`` of float32 (`cloth_env.envs.base.ObservationLayout`); V = ``grid_n ** 2`` (441),
    H x W the camera image (128 x 128). Positions are world-frame metres (table top z = 0, cloth centred
    at the origin when flat), clipped to [-1, 1] x [-1, 1] x [-0.1, 1], which the cloth never leaves.

    | Index             | Observation (``mesh_estimated`` / ``mesh_true``)                 | Min  | Max | Unit |
    |-------------------|------------------------------------------------------------------|------|-----|------|
    | 3i, 3i+1, 3i+2    | x, y, z of vertex i (i < V, row-major, i = row * n + col)         | -1/-0.1 | 1 | m  |
    | 3V, 3V+1, 3V+2    | gripper x, y, z                                                  | -1/-0.1 | 1 | m  |
    | 3V + 3            | holding: 1 while the gripper holds cloth, else 0                 | 0    | 1   | -    |

    ``mesh_estimated`` holds the estimator's prediction from the rendered depth image (checkpoint
    ``checkpoint``); ``mesh_true`` the simulator's vertices (privileged). Vertex ``(n // 2) * n + n // 2``
    (220) is the cloth's centre, whatever the cloth's symmetry. ``depth_noise_std`` > 0 adds Gaussian
    pixel noise of that standard deviation (m) to the rendered depth before it is estimated or observed,
    like a real depth camera (the shipped estimator was trained with up to 4 mm); it is drawn from the
    episode's random generator, so equal seeds still give equal episodes.

    | Index             | Observation (``depth``)                                          | Min  | Max | Unit |
    |-------------------|------------------------------------------------------------------|------|-----|------|
    | r * W + c         | height of the surface seen by pixel (r, c) / camera height:      | 0    | 1   | -    |
    |                   | ``clip((camera_z - depth) / camera_z, 0, 1)``, 0 for the table   |      |     |      |
    | H*W .. H*W + 3    | gripper x, y, z, holding (as above)                              |      |     |      |

    In ``pick_lift`` mode the gripper is open at its home ``(0, 0, height_cap)`` between attempts, and
    after a success it reports where it holds the cloth. In ``picker`` mode it is the picker.

    ## Rewards
    ``reward = reward_lifted + reward_time + reward_success`` with

    - ``reward_lifted = lifted_fraction``: the share of vertices more than ``lift_threshold`` (1 cm) above
      the table, measured at the end of the hold in ``pick_lift`` mode and after the step in ``picker``;
    - ``reward_time = -time_penalty`` (-1 by default) every step;
    - ``reward_success = success_bonus`` (0 by default) on success.

    With the defaults a step earns ``lifted_fraction - 1``: 0 for a success, minus the share left on the
    table otherwise, so the return is highest for the quickest success. (``time_penalty=0`` gives the bare
    lifted fraction, but then every failed attempt still earns about 0.8, and failing twice before
    succeeding returns more than succeeding at once: an agent learns to fail.) ``info`` holds
    ``lifted_fraction``, ``is_success`` (``lifted_fraction >= success_threshold`` = 0.99), the three
    ``reward_*`` terms, ``sim_unstable``, ``attempt`` (grasps so far), ``grasped_vertex`` (-1 for none) and
    ``action_clipped``.

    ## Starting State
    A crumpled cloth at rest: a settled state of 1 to 4 random pick-lift-drag-release actions of
    `cloth_env.data.generator` (see `cloth_env.envs.start_states` for the sources and the on-disk cache), turned
    by a yaw uniform in [0, 2 pi) about its centroid (``start_yaw``), both drawn from ``reset(seed=...)``.
    ``reset(options=...)`` takes ``start_index``, ``start_state`` (``(V, 3)`` m) and ``yaw``.

    ## Episode End
    - Terminated: ``is_success`` (the whole cloth is lifted).
    - Truncated: after ``max_attempts`` (3) failed attempts in ``pick_lift`` mode; by the
      ``max_episode_steps`` of the registration (200: the ``picker`` horizon, which ``pick_lift`` never
      reaches); or when the simulation becomes numerically unstable (``info["sim_unstable"] = True``,
      reward ``-time_penalty`` as if nothing were lifted, the previous observation is returned; call
      ``reset()``, which works as usual).

    ## Arguments
    ``gymnasium.make("ClothLift-v0", **kwargs)`` (after ``import cloth_env``, or with the id
    ``"cloth_env:ClothLift-v0"``) passes these keywords on; the options every task shares (``obs_mode``,
    ``render_mode``, ``checkpoint``, ``scene``, ``start_states``, ...) are in `ClothEnv`'s table.

    | Parameter           | Type            | Default           | Description                                        |
    |---------------------|-----------------|-------------------|----------------------------------------------------|
    | ``action_mode``     | str or None     | "pick_lift"       | "pick_lift" or "picker" (None: the default)        |
    | ``height_cap``      | float           | 0.40              | highest gripper position (m, x cloth side / 0.5)   |
    | ``max_attempts``    | int             | 3                 | ``pick_lift`` attempts per episode                 |
    | ``pick_workspace``  | float           | 0.35              | half side of the pick / picker area (m, scaled)    |
    | ``lift_speed``      | float           | 2.0               | peak gripper speed when lifting / lowering (m/s)   |
    | ``hold_min_time``   | float           | 0.1               | shortest hold before scoring (s)                   |
    | ``hold_max_time``   | float           | 0.3               | longest hold before scoring (s)                    |
    | ``hold_speed_tol``  | float           | 0.5               | swing settled below this vertex speed (m/s)        |
    | ``release_height``  | float           | 0.25              | height at release after a failure (m, scaled)      |
    | ``settle_max_time`` | float           | 0.3               | longest settling after a release (s)               |
    | ``settle_speed_tol``| float           | 0.1               | settled below this mean vertex speed (m/s)         |
    | ``lift_threshold``  | float           | 0.01              | a vertex is lifted above this height (m)           |
    | ``success_threshold``| float          | 0.99              | lifted fraction of a success                       |
    | ``time_penalty``    | float           | 1.0               | reward subtracted every step                       |
    | ``success_bonus``   | float           | 0.0               | reward added on success                            |
    | ``picker_step``     | float           | 0.02              | picker displacement per unit action (m)            |
    | ``picker_substeps`` | int             | 10                | physics steps per ``picker`` step (action repeat)  |
    | ``grasp_reach``     | float           | 0.02              | picker grasps cloth at most this far below (m)     |

    ## Version History
    - v0: first version.
    """

    def __init__(self, *, action_mode: str | None = None, height_cap: float = 0.40, max_attempts: int = 3,
                 pick_workspace: float = 0.35, lift_speed: float = 2.0, hold_min_time: float = 0.1,
                 hold_max_time: float = 0.3, hold_speed_tol: float = 0.5, release_height: float = 0.25,
                 settle_max_time: float = 0.3, settle_speed_tol: float = 0.1, lift_threshold: float = 0.01,
                 success_threshold: float = 0.99, time_penalty: float = 1.0, success_bonus: float = 0.0,
                 picker_step: float = 0.02, picker_substeps: int = 10, grasp_reach: float = 0.02, **kwargs: Any):
        arguments = {k: v for k, v in locals().items() if k not in ("self", "__class__", "kwargs")}
        EzPickle.__init__(self, **arguments, **kwargs)  # pickling rebuilds the env from its arguments
        self._mode = self.check_action_mode(action_mode)
        if not max_attempts > 0:
            raise ValueError(f"max_attempts must be positive, got {max_attempts!r}")
        if not 0 < success_threshold <= 1:
            raise ValueError(f"need success_threshold in (0, 1], got success_threshold={success_threshold}")
        self.lift_threshold = float(lift_threshold)
        self.success_threshold = float(success_threshold)
        self.time_penalty = float(time_penalty)
        self.success_bonus = float(success_bonus)
        self.max_attempts = int(max_attempts)
        self._lengths = (float(height_cap), float(pick_workspace), float(release_height))
        """``(height_cap, pick_workspace, release_height)`` of the 0.5 m cloth (m)."""
        self._lift = PickLiftConfig(
            lift_speed=float(lift_speed), hold_min_time=float(hold_min_time), hold_max_time=float(hold_max_time),
            hold_speed_tol=float(hold_speed_tol), settle_max_time=float(settle_max_time),
            settle_speed_tol=float(settle_speed_tol), lift_threshold=self.lift_threshold)
        self._picker = PickerConfig(step=float(picker_step), substeps=int(picker_substeps),
                                    grasp_reach=float(grasp_reach))
        super().__init__(None, self.max_attempts if self._mode == "pick_lift" else None, **kwargs)

    def build_action(self, scale: float) -> ActionMode:
        """``pick_lift`` or ``picker`` with the height cap, pick workspace and release height scaled."""
        height_cap, pick_workspace, release_height = (length * scale for length in self._lengths)
        self.height_cap, self.pick_workspace = height_cap, pick_workspace
        self.lifter = PickLift(replace(self._lift, pick_workspace=pick_workspace, height_cap=height_cap,
                                       release_height=release_height))
        """The ``pick_lift`` physics (also used by `lift_vertex` in ``picker`` mode)."""
        self.home = self.lifter.home
        if self._mode == "pick_lift":
            return self.lifter
        return make_action(self._mode, picker=replace(self._picker, pick_workspace=pick_workspace,
                                                      height=height_cap))

    # ------------------------------------------------------------------ task
    def score(self) -> float:
        """The lifted fraction (above ``lift_threshold``)."""
        return self.lifted_fraction(self.lift_threshold)

    def is_success(self, score: float) -> bool:
        return score >= self.success_threshold

    def rewards(self, score: float, success: bool) -> dict[str, float]:
        return {"reward_lifted": float(score), "reward_time": -self.time_penalty,
                "reward_success": self.success_bonus if success else 0.0}

    def task_info(self, score: float) -> dict[str, Any]:
        return {"lifted_fraction": float(score)}

    def unstable_score(self) -> float:
        return 0.0  # nothing counts as lifted

    def lift_vertex(self, vertex: int) -> float:
        """Grasp ``vertex``, lift it to ``height_cap``, hold until the swing settles; return the lifted fraction.

        The physics of one ``pick_lift`` attempt up to its score (it does not release; `step` does, after a
        failure). Public for calibration (`cloth_env.envs.calibrate`) and tests.
        """
        self.lifter.lift_vertex(self.sim, vertex)
        return self.score()
