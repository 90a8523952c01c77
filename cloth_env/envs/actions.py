"""Action modes of the cloth tasks: how a ``Box(-1, 1)`` action moves the grippers.

A task (`cloth_env.envs.base.ClothEnv`, a `Task`) owns one `ActionMode`; the mode checks an action, runs its physics
and reports the gripper. Modes are reusable across tasks:

- `PickLift`: pick a point, lift it to a height cap and hold it until the swing settles; unless the task then
  counts the step a success, lower and release (``ClothLift-v0``).
- `PickPlace`: pick a point, lift it clear of the cloth, carry it to a place point, lower and release, let the
  cloth settle (``ClothFlatten-v0``, ``ClothFold-v0``; SoftGym's pick-and-place primitive).
- `Picker`: a SoftGym-style picker, moved a little each step with an action repeat, closed and opened by the
  action's last entry.

Pick points are ``action * workspace`` (m) on the table; the grasped vertex is the top-most one within
``cloth.grasp_radius`` of the point, or the horizontally nearest when none is that close (`ClothSim.vertex_at`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, Protocol

import numpy as np
from gymnasium import spaces

from cloth_env.sim.simulator import ClothSim


class Task(Protocol):
    """What an action mode needs of its task (`cloth_env.envs.base.ClothEnv` is one)."""

    sim: ClothSim

    def score(self) -> float: ...

    def is_success(self, score: float) -> bool: ...


def move_smooth(sim: ClothSim, gripper: int, target: np.ndarray, max_speed: float) -> float:
    """Move ``gripper`` to ``target`` (m) on a minimum-jerk profile peaking at ``max_speed`` (m/s).

    Starting and stopping smoothly makes the hanging cloth swing far less than a constant speed.
    Returns the simulated time (s).
    """
    return sim.move({gripper: target}, max_speed, smooth=True)


@dataclass
class Outcome:
    """What one action did: the grasped vertex (-1: none) and, for modes that score the task while the cloth
    is held (`PickLift`), that score (None: the task scores the state after the step)."""

    vertex: int = -1
    score: float | None = None


class ActionMode:
    """Base of the action modes: a ``Box(-1, 1, (dim,))`` space, its check, and the gripper's report.

    Subclasses set ``name``, ``dim`` and ``entries`` (what each entry means, for error messages) and define
    `apply`; ``grasps`` counts the grasps of the episode (``info["attempt"]``).
    """

    name = ""
    dim = 0
    entries = ""

    def __init__(self) -> None:
        self.space = spaces.Box(-1.0, 1.0, shape=(self.dim,), dtype=np.float32)
        self.grasps = 0

    def reset(self, task: Task) -> None:
        """Called at every episode start."""
        self.grasps = 0

    def check(self, action: Any) -> tuple[np.ndarray, bool]:
        """``(action clipped to [-1, 1] as float64, whether it was clipped)``; raises ValueError on a wrong shape
        or a non-finite entry."""
        shape = self.space.shape
        try:
            a = np.asarray(action, dtype=np.float64)
        except (TypeError, ValueError) as err:
            raise ValueError(f"action must be a float array of shape {shape} in [-1, 1] ({self.name} mode), "
                             f"got {action!r}") from err
        if a.shape != shape:
            raise ValueError(f"action must have shape {shape} ({self.name} mode: {self.entries}, each in "
                             f"[-1, 1]), got shape {a.shape}")
        if not np.isfinite(a).all():
            raise ValueError(f"action must be finite, got {a.tolist()}: expected {shape} floats in [-1, 1]")
        clipped = np.clip(a, -1.0, 1.0)
        return clipped, bool((clipped != a).any())

    def apply(self, task: Task, action: np.ndarray) -> Outcome:
        """Run the action's physics on ``task.sim``."""
        raise NotImplementedError

    def gripper_state(self, task: Task) -> np.ndarray:
        """``(4,)``: gripper x, y, z (m) and holding (1.0 / 0.0)."""
        raise NotImplementedError

    def render_fps(self, timestep: float) -> float:
        """Frames per second of a video of one frame per step."""
        return 2.0


class PickLift(ActionMode):
    """``Box(-1, 1, (2,))``: pick point x, y; lift to ``height_cap`` and hold until the swing settles.

    The hold ends after ``hold_min_time`` once the lifted fraction (above ``lift_threshold``) is unchanged for
    0.05 s and no vertex moves faster than ``hold_speed_tol``, at ``hold_max_time`` at the latest; then the
    task scores the held cloth. Unless that is a success, the gripper lowers to ``release_height``, releases,
    and the cloth settles for at most ``settle_max_time``. Between attempts the gripper is open at its home
    ``(0, 0, height_cap)``.
    """

    name, dim, entries = "pick_lift", 2, "pick x, y"

    def __init__(self, workspace: float, height_cap: float, lift_speed: float, hold_min_time: float,
                 hold_max_time: float, hold_speed_tol: float, release_height: float, settle_max_time: float,
                 settle_speed_tol: float, lift_threshold: float):
        super().__init__()
        self.workspace, self.height_cap, self.lift_speed = workspace, height_cap, lift_speed
        self.hold_min_time, self.hold_max_time, self.hold_speed_tol = hold_min_time, hold_max_time, hold_speed_tol
        self.release_height, self.settle_max_time = release_height, settle_max_time
        self.settle_speed_tol, self.lift_threshold = settle_speed_tol, lift_threshold
        self.home = np.array([0.0, 0.0, height_cap])

    def lift_vertex(self, sim: ClothSim, vertex: int) -> None:
        """Grasp ``vertex``, lift it to ``height_cap`` and hold until the swing settles (no release)."""
        self.grasps += 1
        sim.grasp_vertex(0, vertex)
        x, y, _ = sim.vertices()[vertex]
        move_smooth(sim, 0, np.array([x, y, self.height_cap]), self.lift_speed)
        chunk = max(1, int(round(0.05 / sim.cloth.timestep)))
        elapsed, previous, before = 0.0, -1.0, sim.vertices()
        while elapsed < self.hold_max_time - 1e-9:
            sim.step(chunk)
            elapsed += chunk * sim.cloth.timestep
            now = sim.vertices()
            lifted = float((now[:, 2] > self.lift_threshold).mean())
            speed = float(np.abs(now - before).max()) / (chunk * sim.cloth.timestep)
            if elapsed >= self.hold_min_time - 1e-9 and lifted == previous and speed < self.hold_speed_tol:
                break
            previous, before = lifted, now

    def apply(self, task: Task, action: np.ndarray) -> Outcome:
        sim = task.sim
        vertex = sim.vertex_at(action * self.workspace)
        self.lift_vertex(sim, vertex)
        score = task.score()
        if not task.is_success(score):
            position = sim.gripper_positions()[0]
            if self.release_height < position[2]:
                move_smooth(sim, 0, np.array([position[0], position[1], self.release_height]), self.lift_speed)
            sim.release(0)
            if self.settle_max_time > 0:
                sim.settle(self.settle_max_time, self.settle_speed_tol)
        return Outcome(vertex, score)

    def gripper_state(self, task: Task) -> np.ndarray:
        holding = len(task.sim.grasped[0]) > 0
        position = task.sim.gripper_positions()[0] if holding else self.home
        return np.array([*position, float(holding)], dtype=np.float32)


class PickPlace(ActionMode):
    """``Box(-1, 1, (4 * grippers,))``: pick points x, y, then place points x, y, all times ``workspace`` (m).

    One gripper (``grippers=1``): ``[pick x, pick y, place x, place y]``; two: ``[pick0 x, pick0 y, pick1 x,
    pick1 y, place0 x, place0 y, place1 x, place1 y]``, moved together (SoftGym's ClothFold uses two pickers);
    each gripper holds a vertex and its grid neighbours (a pinch of fixed orientation), so the two grippers
    keep the direction of the line between their vertices: the place points are moved about their middle
    onto that direction, no further apart than the vertices are on the flat cloth (the grippers never stretch
    or shear the cloth between them). Pick points whose pinches would share vertices use one gripper.
    Each gripper grasps the top layer at its pick point (the nearest vertex within ``cloth.grasp_radius`` at
    most a cloth radius below the top-most one there, `ClothSim.vertex_at`). With ``arc = 0`` the grippers lift
    to ``clearance`` above the cloth's highest point, carry at that height to above the place points, lower to
    ``place_height`` and release. With ``arc > 0`` they travel on a half ellipse from pick to place instead,
    ``arc`` times the distance high at its middle (0.5: a half circle, the path of a corner folded over a
    hinge half-way between), so the moving part turns over rather than being dragged. The cloth then settles
    for at most ``settle_max_time``. Moves are minimum-jerk at a peak of ``speed``; the grippers are open at
    ``(0, 0, home_height)`` between actions.
    """

    name = "pick_place"

    def __init__(self, workspace: float = 0.5, clearance: float = 0.05, place_height: float = 0.03,
                 speed: float = 1.0, settle_max_time: float = 1.0, settle_speed_tol: float = 0.05,
                 home_height: float = 0.4, arc: float = 0.0, grippers: int = 1):
        if grippers not in (1, 2):
            raise ValueError(f"pick_place moves 1 or 2 grippers, got {grippers}")
        self.dim, self.grippers = 4 * grippers, grippers
        self.entries = "pick x, y, place x, y" if grippers == 1 else "pick0 x, y, pick1 x, y, place0 x, y, place1 x, y"
        super().__init__()
        if not (workspace > 0 and clearance > 0 and place_height >= 0 and speed > 0 and settle_max_time >= 0
                and arc >= 0):
            raise ValueError("need workspace, clearance and speed > 0 and place_height, settle_max_time, arc >= 0")
        self.workspace, self.clearance, self.place_height, self.arc = workspace, clearance, place_height, arc
        self.speed, self.settle_max_time, self.settle_speed_tol = speed, settle_max_time, settle_speed_tol
        self.home = np.array([0.0, 0.0, home_height])

    def apply(self, task: Task, action: np.ndarray) -> Outcome:
        sim, k = task.sim, self.grippers
        points = action.reshape(2 * k, 2) * self.workspace
        picks, places = points[:k], points[k:]
        grasped = [sim.vertex_at(point, layer=sim.cloth.radius) for point in picks]
        n = sim.cloth.grid_n
        if k == 2 and max(abs(a - b) for a, b in zip(divmod(grasped[0], n), divmod(grasped[1], n), strict=True)) <= 2:
            grasped = grasped[:1]  # pinches that would share vertices: one gripper holds the first
        v = sim.vertices().astype(np.float64)
        if len(grasped) == 2:
            places = self._keep_line(places, v[grasped[0], :2], v[grasped[1], :2],
                                     float(np.linalg.norm(np.subtract(*sim.rest_positions()[grasped]))))
        for g, vertex in enumerate(grasped):
            sim.grasp_vertex(g, vertex)
        self.grasps += 1
        held = range(len(grasped))
        start = {g: sim.gripper_positions()[g].astype(np.float64) for g in held}
        end = {g: np.array([*places[g], self.place_height]) for g in held}
        reach = max(float(np.linalg.norm(end[g][:2] - start[g][:2])) for g in held)
        if self.arc > 0:
            def path(g: int) -> Callable[[float], np.ndarray]:
                a, b = start[g], end[g]
                return lambda s: a + (b - a) * s + np.array([0.0, 0.0, self.arc * reach * np.sin(np.pi * s)])

            length = reach * (1 + 2 * self.arc)  # about the half ellipse's length
            sim.follow({g: path(g) for g in held}, length / self.speed * 1.875)
        else:
            top = float(sim.vertices()[:, 2].max()) + self.clearance
            sim.move({g: np.array([start[g][0], start[g][1], top]) for g in held}, self.speed, smooth=True)
            sim.move({g: np.array([end[g][0], end[g][1], top]) for g in held}, self.speed, smooth=True)
            sim.move(end, self.speed, smooth=True)
        sim.release()
        if self.settle_max_time > 0:
            sim.settle(self.settle_max_time, self.settle_speed_tol)
        return Outcome(grasped[0])

    @staticmethod
    def _keep_line(places: np.ndarray, a: np.ndarray, b: np.ndarray, rest: float) -> np.ndarray:
        """Place points ``(2, 2)`` moved so that the grippers' line keeps the direction of ``b - a`` (the grasped
        vertices' xy) and their distance stays between ``rest`` (their distance on the flat cloth) and the smaller of
        their current distance and ``0.3 rest``; the middle is kept."""
        now = float(np.linalg.norm(b - a))
        u = (b - a) / max(now, 1e-9)
        wanted = float((places[1] - places[0]) @ u)
        spread = float(np.clip(wanted, min(now, 0.3 * rest), rest))
        middle = places.mean(axis=0)
        return np.stack([middle - u * spread / 2, middle + u * spread / 2])

    def gripper_state(self, task: Task) -> np.ndarray:
        return np.array([*self.home, 0.0], dtype=np.float32)

    def render_fps(self, timestep: float) -> float:
        return 1.0


class Picker(ActionMode):
    """``Box(-1, 1, (4,))``: picker dx, dy, dz (times ``step`` m) and grasp (> 0 close, <= 0 open).

    Each step first opens or closes the picker, then moves it in a straight line over ``substeps`` physics
    steps. Closing grasps the top-most vertex within ``cloth.grasp_radius`` of the picker's xy if that vertex is
    at most ``grasp_reach`` below the picker (the picker snaps to it); otherwise nothing is held and the next
    closed step tries again. The picker stays inside ``|x|, |y| <= workspace`` and ``0 <= z <= height``; it starts
    each episode at ``(0, 0, height)``.
    """

    name, dim, entries = "picker", 4, "dx, dy, dz, grasp"

    def __init__(self, step: float = 0.02, substeps: int = 10, workspace: float = 0.35, height: float = 0.4,
                 grasp_reach: float = 0.02):
        super().__init__()
        if not (step > 0 and substeps > 0 and workspace > 0 and height > 0 and grasp_reach >= 0):
            raise ValueError("need picker step, substeps, workspace and height > 0 and grasp_reach >= 0")
        self.step, self.substeps, self.workspace = step, int(substeps), workspace
        self.height, self.grasp_reach = height, grasp_reach
        self.home = np.array([0.0, 0.0, height])
        self.position = self.home.copy()

    def reset(self, task: Task) -> None:
        super().reset(task)
        self.position = self.home.copy()

    def apply(self, task: Task, action: np.ndarray) -> Outcome:
        sim, vertex = task.sim, -1
        holding = len(sim.grasped[0]) > 0
        if action[3] <= 0 and holding:
            sim.release(0)
        elif action[3] > 0 and not holding:
            candidate = sim.vertex_at(self.position[:2])
            v = sim.vertices()[candidate]
            near = np.linalg.norm(v[:2] - self.position[:2]) <= sim.cloth.grasp_radius + 1e-9
            if near and self.position[2] - v[2] <= self.grasp_reach:
                self.grasps += 1
                vertex = sim.grasp_vertex(0, candidate)
                self.position = v.astype(np.float64)
        lo = np.array([-self.workspace, -self.workspace, 0.0])
        hi = np.array([self.workspace, self.workspace, self.height])
        start = self.position.copy()
        target = np.clip(start + action[:3] * self.step, lo, hi)
        if len(sim.grasped[0]) > 0:
            for k in range(1, self.substeps + 1):
                sim.move({0: start + (target - start) * (k / self.substeps)}, speed=1e9)
        else:
            sim.step(self.substeps)
        self.position = target
        return Outcome(vertex)

    def gripper_state(self, task: Task) -> np.ndarray:
        return np.array([*self.position, float(len(task.sim.grasped[0]) > 0)], dtype=np.float32)

    def render_fps(self, timestep: float) -> float:
        return 1.0 / (self.substeps * timestep)


def pick_place_or_picker(action_mode: str, workspace: float, clearance: float, place_height: float, speed: float,
                         settle_max_time: float, picker_step: float, picker_substeps: int, picker_height: float,
                         grasp_reach: float, arc: float = 0.0) -> ActionMode:
    """The action of a pick-and-place task's ``action_mode``: ``"pick_place"`` (one gripper), ``"dual_pick_place"``
    (two) or ``"picker"``."""
    if action_mode == "picker":
        return Picker(float(picker_step), int(picker_substeps), float(workspace), float(picker_height),
                      float(grasp_reach))
    return PickPlace(float(workspace), float(clearance), float(place_height), float(speed), float(settle_max_time),
                     arc=float(arc), grippers=2 if action_mode == "dual_pick_place" else 1)
