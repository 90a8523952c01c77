"""Action modes of the cloth tasks: how a ``Box(-1, 1)`` action moves the grippers.

A task (`cloth_env.envs.base.ClothEnv`, a `Task`) owns one `ActionMode`; the mode checks an action, runs its physics
(`ActionMode.apply`, then `ActionMode.finish` once the task has scored the state) and reports the gripper. Modes are
reusable across tasks:

- `PickLift`: pick a point, lift it to a height cap and hold it until the swing settles; unless the task counts
  the held cloth a success, lower and release it in `finish` (``ClothLift-v0``).
- `PickPlace`: pick a point, lift it clear of the cloth, carry it to a place point, lower and release, let the
  cloth settle (``ClothFlatten-v0``, ``ClothFold-v0``; SoftGym's pick-and-place primitive).
- `Picker`: a SoftGym-style picker, moved a little each step with an action repeat, closed and opened by the
  action's last entry.

Pick points are ``action * workspace`` (m) on the table; the grasped vertex is the top-most one within
``cloth.grasp_radius`` of the point, or the horizontally nearest when none is that close (`ClothSim.vertex_at`).
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import TYPE_CHECKING, Any, Protocol

import numpy as np
from gymnasium import spaces

if TYPE_CHECKING:  # the module loads no MuJoCo, so the CLI's choices can read ACTION_MODES
    from cloth_env.sim.simulator import ClothSim

ACTION_MODES = ("pick_lift", "pick_place", "dual_pick_place", "picker")
"""Every action mode name: `PickLift`, `PickPlace` with one and two grippers, `Picker` (`make_action`)."""


class Task(Protocol):
    """What an action mode needs of its task (`cloth_env.envs.base.ClothEnv` is one): its simulator."""

    sim: ClothSim


def move_smooth(sim: ClothSim, gripper: int, target: np.ndarray, max_speed: float) -> float:
    """Move ``gripper`` to ``target`` (m) on a minimum-jerk profile peaking at ``max_speed`` (m/s).

    Starting and stopping smoothly makes the hanging cloth swing far less than a constant speed.
    Returns the simulated time (s).
    """
    return sim.move({gripper: target}, max_speed, smooth=True)


class ActionMode:
    """Base of the action modes: a ``Box(-1, 1, (dim,))`` space, its check, and the gripper's report.

    Subclasses set the class attribute ``name``, pass ``dim`` and ``entries`` (what each entry means, for error
    messages) to ``__init__`` and define `apply` (and `finish` where the physics goes on after the task scored the
    state); ``grasps`` counts the grasps of the episode (``info["attempt"]``).
    """

    name = ""

    def __init__(self, dim: int, entries: str) -> None:
        self.dim, self.entries = int(dim), entries
        self.space = spaces.Box(-1.0, 1.0, shape=(self.dim,), dtype=np.float32)
        self.grasps = 0
        self.motion: tuple[np.ndarray, np.ndarray] | None = None
        """The last action's pick and place points (m), ``(K, 2)`` each for its K grippers, where the mode is a
        pick-and-place (what tracking carries the estimate through); None before the first or otherwise."""

    def reset(self, task: Task) -> None:
        """Called at every episode start."""
        self.grasps, self.motion = 0, None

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

    def apply(self, task: Task, action: np.ndarray) -> int:
        """Run the action's physics on ``task.sim`` up to the state the task scores; return the grasped vertex
        (-1: none)."""
        raise NotImplementedError

    def finish(self, task: Task, success: bool) -> None:
        """Run the physics that follows the task's score of the state `apply` left (``success``: whether it
        completed the task); the observation shows the state after it. Nothing by default."""

    def gripper_state(self, task: Task) -> np.ndarray:
        """``(4,)``: gripper x, y, z (m) and holding (1.0 / 0.0)."""
        raise NotImplementedError

    def render_fps(self, timestep: float) -> float:
        """Frames per second of a video of one frame per step."""
        return 2.0


@dataclass(frozen=True)
class PickLiftConfig:
    """`PickLift`'s settings (lengths in m, speeds in m/s, times in s)."""

    pick_workspace: float = 0.35
    """Pick points are ``action * pick_workspace``."""
    height_cap: float = 0.40
    """Height the gripper lifts to (and its home height)."""
    lift_speed: float = 2.0
    """Peak gripper speed when lifting and lowering."""
    hold_min_time: float = 0.1
    hold_max_time: float = 0.3
    hold_speed_tol: float = 0.5
    """The swing has settled when no vertex moves faster."""
    release_height: float = 0.25
    settle_max_time: float = 0.3
    settle_speed_tol: float = 0.1
    lift_threshold: float = 0.01
    """A vertex is lifted above this height."""

    def __post_init__(self) -> None:
        for name in ("pick_workspace", "height_cap", "lift_speed", "hold_max_time", "hold_speed_tol",
                     "settle_speed_tol"):
            if not getattr(self, name) > 0:
                raise ValueError(f"{name} must be positive, got {getattr(self, name)!r}")
        if not 0 <= self.hold_min_time <= self.hold_max_time or self.settle_max_time < 0:
            raise ValueError("need 0 <= hold_min_time <= hold_max_time and settle_max_time >= 0")
        if not 0 < self.lift_threshold < self.height_cap:
            raise ValueError(f"need 0 < lift_threshold < height_cap, got lift_threshold={self.lift_threshold}, "
                             f"height_cap={self.height_cap}")


class PickLift(ActionMode):
    """``Box(-1, 1, (2,))``: pick point x, y; lift to ``height_cap`` and hold until the swing settles.

    The hold ends after ``hold_min_time`` once the lifted fraction (above ``lift_threshold``) is unchanged for
    0.05 s and no vertex moves faster than ``hold_speed_tol``, at ``hold_max_time`` at the latest; then the
    task scores the held cloth. Unless that is a success, the gripper lowers to ``release_height``, releases,
    and the cloth settles for at most ``settle_max_time``. Between attempts the gripper is open at its home
    ``(0, 0, height_cap)``. Settings: `PickLiftConfig`.
    """

    name = "pick_lift"

    def __init__(self, config: PickLiftConfig | None = None):
        super().__init__(2, "pick x, y")
        self.config = c = config or PickLiftConfig()
        self.workspace, self.height_cap, self.lift_speed = c.pick_workspace, c.height_cap, c.lift_speed
        self.hold_min_time, self.hold_max_time, self.hold_speed_tol = c.hold_min_time, c.hold_max_time, c.hold_speed_tol
        self.release_height, self.settle_max_time = c.release_height, c.settle_max_time
        self.settle_speed_tol, self.lift_threshold = c.settle_speed_tol, c.lift_threshold
        self.home = np.array([0.0, 0.0, c.height_cap])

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

    def apply(self, task: Task, action: np.ndarray) -> int:
        vertex = task.sim.vertex_at(action * self.workspace)
        self.lift_vertex(task.sim, vertex)
        return vertex

    def finish(self, task: Task, success: bool) -> None:
        """Unless the held cloth was a success: lower to ``release_height``, release, settle."""
        sim = task.sim
        if success or not sim.holding:
            return
        position = sim.gripper_positions()[0]
        if self.release_height < position[2]:
            move_smooth(sim, 0, np.array([position[0], position[1], self.release_height]), self.lift_speed)
        sim.release(0)
        if self.settle_max_time > 0:
            sim.settle(self.settle_max_time, self.settle_speed_tol)

    def gripper_state(self, task: Task) -> np.ndarray:
        holding = len(task.sim.grasped[0]) > 0
        position = task.sim.gripper_positions()[0] if holding else self.home
        return np.array([*position, float(holding)], dtype=np.float32)


@dataclass(frozen=True)
class PickPlaceConfig:
    """`PickPlace`'s settings (lengths in m, speeds in m/s, times in s)."""

    pick_workspace: float = 0.5
    """Pick and place points are ``action * pick_workspace``."""
    clearance: float = 0.05
    """Carry height above the cloth's highest point (``arc = 0``)."""
    place_height: float = 0.03
    move_speed: float = 1.0
    """Peak gripper speed."""
    settle_max_time: float = 1.0
    settle_speed_tol: float = 0.05
    home_height: float = 0.4
    arc: float = 0.0
    """Height of the carry's half ellipse over its length; 0: lift, carry and lower in straight lines."""
    grippers: int = 1

    def __post_init__(self) -> None:
        if self.grippers not in (1, 2):
            raise ValueError(f"pick_place moves 1 or 2 grippers, got {self.grippers}")
        if not (self.pick_workspace > 0 and self.clearance > 0 and self.place_height >= 0 and self.move_speed > 0
                and self.settle_max_time >= 0 and self.arc >= 0):
            raise ValueError("need pick_workspace, clearance and move_speed > 0 and place_height, settle_max_time, "
                             "arc >= 0")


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
    for at most ``settle_max_time``. Moves are minimum-jerk at a peak of ``move_speed``; the grippers are open
    at ``(0, 0, home_height)`` between actions. Settings: `PickPlaceConfig`.
    """

    name = "pick_place"

    def __init__(self, config: PickPlaceConfig | None = None):
        c = config or PickPlaceConfig()
        super().__init__(4 * c.grippers, "pick x, y, place x, y" if c.grippers == 1
                         else "pick0 x, y, pick1 x, y, place0 x, y, place1 x, y")
        self.config, self.grippers = c, c.grippers
        self.workspace, self.clearance, self.place_height = c.pick_workspace, c.clearance, c.place_height
        self.arc = c.arc
        self.speed, self.settle_max_time, self.settle_speed_tol = c.move_speed, c.settle_max_time, c.settle_speed_tol
        self.home = np.array([0.0, 0.0, c.home_height])

    def apply(self, task: Task, action: np.ndarray) -> int:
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
        self.motion = (np.array(picks[:len(grasped)]), np.array(places[:len(grasped)]))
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
        return grasped[0]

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


@dataclass(frozen=True)
class PickerConfig:
    """`Picker`'s settings (lengths in m)."""

    step: float = 0.02
    """Displacement per unit action and step."""
    substeps: int = 10
    """Physics steps per step (the action repeat)."""
    pick_workspace: float = 0.35
    """The picker stays inside ``|x|, |y| <= pick_workspace``."""
    height: float = 0.4
    """Highest picker position (and its home height)."""
    grasp_reach: float = 0.02
    """Closing grasps cloth at most this far below the picker."""

    def __post_init__(self) -> None:
        if not (self.step > 0 and self.substeps > 0 and self.pick_workspace > 0 and self.height > 0
                and self.grasp_reach >= 0):
            raise ValueError("need picker step, substeps, pick_workspace and height > 0 and grasp_reach >= 0")


class Picker(ActionMode):
    """``Box(-1, 1, (4,))``: picker dx, dy, dz (times ``step`` m) and grasp (> 0 close, <= 0 open).

    Each step first opens or closes the picker, then moves it in a straight line over ``substeps`` physics
    steps. Closing grasps the top-most vertex within ``cloth.grasp_radius`` of the picker's xy if that vertex is
    at most ``grasp_reach`` below the picker (the picker snaps to it); otherwise nothing is held and the next
    closed step tries again. The picker stays inside ``|x|, |y| <= pick_workspace`` and ``0 <= z <= height``; it
    starts each episode at ``(0, 0, height)``. Settings: `PickerConfig`.
    """

    name = "picker"

    def __init__(self, config: PickerConfig | None = None):
        super().__init__(4, "dx, dy, dz, grasp")
        self.config = c = config or PickerConfig()
        self.step, self.substeps, self.workspace = c.step, int(c.substeps), c.pick_workspace
        self.height, self.grasp_reach = c.height, c.grasp_reach
        self.home = np.array([0.0, 0.0, c.height])
        self.position = self.home.copy()

    def reset(self, task: Task) -> None:
        super().reset(task)
        self.position = self.home.copy()

    def apply(self, task: Task, action: np.ndarray) -> int:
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
        return vertex

    def gripper_state(self, task: Task) -> np.ndarray:
        return np.array([*self.position, float(len(task.sim.grasped[0]) > 0)], dtype=np.float32)

    def render_fps(self, timestep: float) -> float:
        return 1.0 / (self.substeps * timestep)


def make_action(action_mode: str, pick_place: PickPlaceConfig | None = None, picker: PickerConfig | None = None,
                pick_lift: PickLiftConfig | None = None) -> ActionMode:
    """The `ActionMode` of ``action_mode`` (`ACTION_MODES`) with its config: ``"pick_lift"``, ``"pick_place"``
    (one gripper), ``"dual_pick_place"`` (`PickPlace` with two, whatever ``pick_place.grippers`` says) or
    ``"picker"``."""
    if action_mode == "pick_lift":
        return PickLift(pick_lift)
    if action_mode in ("pick_place", "dual_pick_place"):
        grippers = 2 if action_mode == "dual_pick_place" else 1
        return PickPlace(replace(pick_place or PickPlaceConfig(), grippers=grippers))
    if action_mode == "picker":
        return Picker(picker)
    raise ValueError(f"unknown action_mode {action_mode!r}; valid modes are {ACTION_MODES}")
