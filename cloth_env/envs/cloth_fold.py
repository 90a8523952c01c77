"""`ClothFoldEnv` (``ClothFold-v0``): fold a flat cloth in half along a given line."""

from __future__ import annotations

import os
from dataclasses import replace
from typing import Any

import numpy as np
from gymnasium.utils import EzPickle

from cloth_env.envs.actions import ActionMode, PickerConfig, PickPlaceConfig, make_action
from cloth_env.envs.base import ClothEnv

FOLD_LINES = ("mid_row", "mid_col", "diagonal")
"""The fold lines, in grid terms: across the middle row (vertex (r, c) meets (n-1-r, c)), across the middle
column ((r, c) meets (r, n-1-c)), and along the triangulated diagonal r = c ((r, c) meets (c, r)). The other
diagonal crosses the cells' diagonal edges, which cannot bend."""
DRIFT_WEIGHT = 1.2
"""Weight of the fixed half's mean drift from its start in the fold distance (SoftGym's ClothFold)."""


def fold_halves(grid_n: int, line: str) -> tuple[np.ndarray, np.ndarray]:
    """``(a, b)``: ``(K,)`` int64 vertex indices of the two halves of ``line``, ``b[k]`` the partner of ``a[k]``
    (vertices on the line itself belong to neither)."""
    r, c = np.divmod(np.arange(grid_n * grid_n), grid_n)
    if line == "mid_row":
        a = np.flatnonzero(r < (grid_n - 1) / 2)
        return a, (grid_n - 1 - r[a]) * grid_n + c[a]
    if line == "mid_col":
        a = np.flatnonzero(c < (grid_n - 1) / 2)
        return a, r[a] * grid_n + (grid_n - 1 - c[a])
    if line == "diagonal":
        a = np.flatnonzero(r > c)
        return a, c[a] * grid_n + r[a]
    if line == "anti_diagonal":  # never a task's line; a mesh in a turned labelling shows the diagonal as it
        a = np.flatnonzero(r + c > grid_n - 1)
        return a, (grid_n - 1 - c[a]) * grid_n + (grid_n - 1 - r[a])
    raise ValueError(f"unknown fold line {line!r}; valid lines are {FOLD_LINES}")


def line_direction(vertices: np.ndarray, grid_n: int, line: str) -> np.ndarray:
    """``(2,)`` unit world direction of ``line`` on the cloth ``vertices (V, 3)``, as an angle in [0, pi)."""
    g = np.asarray(vertices, dtype=np.float64).reshape(grid_n, grid_n, 3)[..., :2]
    d = {"mid_row": g[:, -1] - g[:, 0], "mid_col": g[-1, :] - g[0, :], "diagonal": g[-1:, -1:] - g[:1, :1],
         "anti_diagonal": g[-1:, :1] - g[:1, -1:]}[line].reshape(-1, 2).sum(axis=0)
    angle = np.arctan2(d[1], d[0]) % np.pi
    return np.array([np.cos(angle), np.sin(angle)])


def fold_distance(vertices: np.ndarray, start: np.ndarray, grid_n: int, line: str) -> tuple[float, float]:
    """``(distance, gap)`` of the better half: ``gap`` the moving half's mean distance to its partners (m),
    ``distance = gap + DRIFT_WEIGHT * the fixed half's mean drift from start`` (m), minimised over which half
    moves."""
    a, b = fold_halves(grid_n, line)
    v, s = np.asarray(vertices, dtype=np.float64), np.asarray(start, dtype=np.float64)
    gap = float(np.linalg.norm(v[a] - v[b], axis=1).mean())
    best = (np.inf, np.inf)
    for fixed in (b, a):
        drift = float(np.linalg.norm(v[fixed] - s[fixed], axis=1).mean())
        best = min(best, (gap + DRIFT_WEIGHT * drift, gap))
    return best


class ClothFoldEnv(ClothEnv, EzPickle):
    """Fold a flat cloth in half along a line given in the observation (SoftGym's ClothFold).

    ## Description
    A square cloth (0.5 m, 21x21) lies flat with small wrinkles, turned by a uniform yaw and moved up to
    5 cm. The episode names a fold line through the cloth's centre (`FOLD_LINES`: the middle row, the middle
    column or the triangulated diagonal, uniformly), and the observation gives its world direction. Folding
    brings each vertex of one half onto its mirror partner across the line (partners come from the grid,
    fixed at reset); which half moves is free. The fold distance (`fold_distance`) is the moving half's mean
    distance to its partners plus 1.2 times the fixed half's mean drift, the smaller of the two ways; the
    score maps it to ``1 - distance / distance at reset`` (0 flat, 1 folded, clipped to [0, 1]).

    ## Action Space
    ``action_mode="dual_pick_place"`` (default): ``Box(-1, 1, (8,))``, two grippers' pick points x, y, then
    their place points x, y, all times ``pick_workspace`` (`cloth_env.envs.actions.PickPlace` with two
    grippers, as SoftGym's ClothFold uses two pickers): both grasp, travel together on a half ellipse
    ``arc`` (0.3) times the distance high, lower to ``place_height`` (2 cm) and release; at most
    ``max_actions`` (4) per episode. Two pick points on one vertex use one gripper. ``"pick_place"``: one
    gripper, ``Box(-1, 1, (4,))``, the same motion. ``"picker"``: the SoftGym-style picker; horizon 200 steps.
    A mid-line fold needs both corners of the moving edge carried at once: one corner at a time drags the
    cloth.

    ## Observation Space
    As in ``ClothFlatten-v0``, then 2 goal entries: the fold line's world direction ``(cos a, sin a)`` with
    ``a`` in [0, pi) (`cloth_env.envs.base.ObservationLayout.split` names them ``goal``). Which line it is
    follows from the mesh: the one of `FOLD_LINES` with that direction.

    ## Rewards
    ``reward = reward_fold``, the step's change of ``1 - distance / distance at reset`` before clipping (so an
    episode's return is the unclipped final score, and a step that disturbs the cloth costs reward even where
    the score stays at 0). ``info`` holds ``score``, ``fold_distance`` and
    ``fold_gap`` (m, as in `fold_distance`), ``fold_line``, ``is_success`` (``fold_gap`` < ``success_gap``,
    2 cm; two cloth radii, 8 mm, is the floor of two layers), ``sim_unstable``, ``attempt``,
    ``grasped_vertex``, ``action_clipped``.

    ## Starting State
    ``start_states="flat"`` (default): a flat cloth drawn at every reset (`start_states.flat_start_state`);
    ``"eval"``: the shipped flat evaluation states; then a uniform yaw. ``reset(options={"fold_line": ...})``
    picks the line (with the base options ``start_index``, ``start_state``, ``yaw``).

    ## Episode End
    Terminated on ``is_success``; truncated after ``max_actions``, by ``max_episode_steps`` (200) in
    ``picker`` mode, or on an unstable simulation.

    ## Arguments
    ``max_actions`` (4), ``success_gap`` (0.02 m), ``fold_lines`` (the lines drawn from, default all of
    `FOLD_LINES`), ``arc`` (0.3: the carry's height over its length; 0 lifts, carries and lowers in straight
    lines as ``ClothFlatten-v0`` does, which drags the moving half), ``place_height`` (0.02 m), the other
    arguments of ``ClothFlatten-v0`` but ``max_actions``/``success_coverage``, and the options of `ClothEnv`,
    with ``start_states="flat"``.

    ## Version History
    - v0: first version.
    """

    def __init__(self, *, action_mode: str | None = None, max_actions: int = 4, success_gap: float = 0.02,
                 fold_lines: tuple[str, ...] = FOLD_LINES, pick_workspace: float = 0.5, clearance: float = 0.05,
                 place_height: float = 0.02, move_speed: float = 1.0, arc: float = 0.3, settle_max_time: float = 1.0,
                 picker_step: float = 0.02, picker_substeps: int = 10, picker_height: float = 0.3,
                 grasp_reach: float = 0.02, start_states: str | os.PathLike = "flat", **kwargs: Any):
        arguments = {k: v for k, v in locals().items() if k not in ("self", "__class__", "kwargs")}
        EzPickle.__init__(self, **arguments, **kwargs)
        self._mode = self.check_action_mode(action_mode)
        fold_lines = tuple(fold_lines)
        if not fold_lines or set(fold_lines) - set(FOLD_LINES):
            raise ValueError(f"fold_lines must be a non-empty subset of {FOLD_LINES}, got {fold_lines}")
        if max_actions < 1 or not success_gap > 0:
            raise ValueError(f"need max_actions >= 1 and success_gap > 0, got {max_actions}, {success_gap}")
        self._lengths = (float(pick_workspace), float(success_gap))
        """``(pick_workspace, success_gap)`` of the 0.5 m cloth (m)."""
        self._place = PickPlaceConfig(clearance=clearance, place_height=place_height, move_speed=move_speed,
                                      settle_max_time=settle_max_time, arc=arc)
        self._picker = PickerConfig(picker_step, int(picker_substeps), height=picker_height, grasp_reach=grasp_reach)
        self.fold_lines = fold_lines
        self.fold_line = fold_lines[0]
        self.fold_start: np.ndarray | None = None
        self._direction, self._start_distance = np.zeros(2), 1.0
        self._last_progress = 0.0
        """`_progress` at the last reward."""
        self._pending_line: str | None = None
        super().__init__(None, None if self._mode == "picker" else int(max_actions), goal_dim=2,
                         start_states=start_states, **kwargs)

    def build_action(self, scale: float) -> ActionMode:
        """``pick_place`` or ``picker`` with the pick workspace and the success gap scaled."""
        workspace, self.success_gap = (length * scale for length in self._lengths)
        return make_action(self._mode, replace(self._place, pick_workspace=workspace),
                           replace(self._picker, pick_workspace=workspace))

    def reset(self, *, seed: int | None = None, options: dict[str, Any] | None = None
              ) -> tuple[np.ndarray, dict[str, Any]]:
        options = dict(options or {})
        line = options.pop("fold_line", None)
        if line is not None and line not in self.fold_lines:
            raise ValueError(f"fold_line must be one of {self.fold_lines}, got {line!r}")
        self._pending_line = line
        return super().reset(seed=seed, options=options)

    def reset_task(self) -> None:
        n = self.scene.cloth.grid_n
        line = self._pending_line
        if line is None:
            line = self.fold_lines[int(self.np_random.integers(len(self.fold_lines)))]
        self.fold_line = line
        self.fold_start = fold_start = self.sim.vertices()
        self._direction = line_direction(fold_start, n, self.fold_line)
        self._start_distance = max(self._distance()[0], 1e-6)
        self._last_progress = 0.0

    def _distance(self) -> tuple[float, float]:
        assert self.fold_start is not None, "reset() sets the fold's start state"
        return fold_distance(self.sim.vertices(), self.fold_start, self.scene.cloth.grid_n, self.fold_line)

    def goal(self) -> np.ndarray:
        return self._direction.astype(np.float32)

    def score(self) -> float:
        """``1 - fold distance / fold distance at reset``, clipped to [0, 1]."""
        return float(np.clip(self._progress(), 0.0, 1.0))

    def _progress(self) -> float:
        """``1 - fold distance / fold distance at reset`` of the current state, unclipped."""
        return 1.0 - self._distance()[0] / self._start_distance

    def is_success(self, score: float) -> bool:
        return self._distance()[1] < self.success_gap

    def rewards(self, score: float, success: bool) -> dict[str, float]:
        progress = self._progress()
        if not np.isfinite(progress):  # an unstable simulation's state: no progress
            progress = self._last_progress
        reward, self._last_progress = progress - self._last_progress, progress
        return {"reward_fold": float(reward)}

    def task_info(self, score: float) -> dict[str, Any]:
        distance, gap = self._distance()
        return {"fold_distance": distance, "fold_gap": gap, "fold_line": self.fold_line}
