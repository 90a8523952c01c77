"""`ClothSim`: the MuJoCo cloth on a table, grasped and moved by up to two mocap grippers."""

from __future__ import annotations

from collections.abc import Callable, Mapping

import numpy as np
from numpy.typing import ArrayLike

from cloth_env.sim.config import ClothConfig, SceneConfig
from cloth_env.sim.scene import GRASP_SLOTS, NUM_GRIPPERS, PARK_Z, build_model, grasp_equality_name, mujoco
from clothlift.core.grasp import grasp_vertex

PHYSICS_REVISION = 2
"""Revision of how `ClothSim` steps a config (substeps, the settle rule): with MuJoCo's version the physics
identity of stored states (`physics_identity`); raised whenever the stepping of a config changes (an option
that steps otherwise, as `ClothConfig.held_young`, is a field of the config). Records without a physics entry
were made under MuJoCo 4.0.1 or older."""


def physics_identity() -> dict[str, str | int]:
    """What besides a config decides the states a simulation gives: ``{"mujoco": version, "revision":
    PHYSICS_REVISION}``. Every stored request and cache key of simulated states holds it, so states of another
    MuJoCo or another stepping are never continued or reused as if they were this one's."""
    return {"mujoco": mujoco.__version__, "revision": PHYSICS_REVISION}


def _grasp_equalities(model: mujoco.MjModel) -> np.ndarray:
    """Ids of the grasp equalities in ``model``, ``(NUM_GRIPPERS, GRASP_SLOTS)``."""
    return np.array([[mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_EQUALITY, grasp_equality_name(g, s))
                      for s in range(GRASP_SLOTS)] for g in range(NUM_GRIPPERS)])


class SimulationUnstableError(RuntimeError):
    """The physics produced NaN, infinite or exploding state; the episode must be reset."""


class ClothSim:
    """The cloth scene's physics: reset, grasp, move, release, settle, read vertices.

    Vertex arrays are ``(V, 3)`` float32 world positions in metres, ``V = n * n``, in row-major grid
    order ``index = row * n + col`` with ``row`` the x-index and ``col`` the y-index of the flat grid
    (the order of MuJoCo's flexcomp grid, the dataset and the estimator's template).

    Args:
        config: the scene (cloth, camera); a `ClothConfig` alone uses the default camera.
    """

    def __init__(self, config: SceneConfig | ClothConfig | None = None):
        if config is None:
            config = SceneConfig()
        elif isinstance(config, ClothConfig):
            config = SceneConfig(cloth=config)
        self.config = config
        self.cloth = config.cloth
        self.model = build_model(config)
        self.data = mujoco.MjData(self.model)
        m = self.model
        flex = mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_FLEX, "cloth")
        start, count = int(m.flex_vertadr[flex]), int(m.flex_vertnum[flex])
        self._vertex_bodies = m.flex_vertbodyid[start:start + count].copy()
        body_dofs = [m.body_dofadr[b] for b in self._vertex_bodies]
        if body_dofs != list(range(body_dofs[0], body_dofs[0] + 3 * count, 3)):
            raise RuntimeError("unexpected flex joint layout: vertex dofs are not contiguous")
        self._dofs = slice(body_dofs[0], body_dofs[0] + 3 * count)
        self._rest_pos = m.body_pos[self._vertex_bodies].astype(np.float64)
        edges = m.flex_edge[m.flex_edgeadr[flex]:m.flex_edgeadr[flex] + m.flex_edgenum[flex]]
        self._edges = edges.astype(np.int64)
        self._edge_rest = np.linalg.norm(self._rest_pos[edges[:, 0]] - self._rest_pos[edges[:, 1]], axis=1)
        self._eq_timeconst = m.eq_solref[:, 0].copy()  # edge and grasp constraints, at the full timestep
        self._grip_mocap = [int(m.body_mocapid[mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, f"gripper{g}")])
                            for g in range(NUM_GRIPPERS)]
        self._grasp_eq = _grasp_equalities(m)
        self._held_model: mujoco.MjModel | None = None
        if self.cloth.held_elastic:  # the twin for held steps (`ClothConfig.held_young`); no state of its own
            self._held_model = build_model(config, held=True)
            self._held_data = mujoco.MjData(self._held_model)
            self._held_eq = _grasp_equalities(self._held_model)
        self.grasped: list[np.ndarray] = [np.zeros(0, dtype=np.int64) for _ in range(NUM_GRIPPERS)]
        self.steps_taken = 0
        """Physics steps simulated since construction (never reset; for benchmarks)."""
        self.reset()

    # ------------------------------------------------------------------ state accessors
    @property
    def num_vertices(self) -> int:
        return len(self._vertex_bodies)

    @property
    def time(self) -> float:
        """Simulated time since the last reset (s)."""
        return float(self.data.time)

    def vertices(self) -> np.ndarray:
        """Current vertex positions, ``(V, 3)`` float32 metres (a fresh copy)."""
        q = self.data.qpos[self._dofs].reshape(-1, 3)
        return (self._rest_pos + q).astype(np.float32)

    def rest_positions(self) -> np.ndarray:
        """The flat cloth's vertex positions, ``(V, 3)`` float64 metres (rest lengths come from them)."""
        return self._rest_pos.copy()

    def vertex_velocities(self) -> np.ndarray:
        """Current vertex velocities, ``(V, 3)`` float32 m/s."""
        return self.data.qvel[self._dofs].reshape(-1, 3).astype(np.float32)

    @property
    def holding(self) -> bool:
        """Whether either gripper holds the cloth."""
        return any(len(g) for g in self.grasped)

    def gripper_positions(self) -> np.ndarray:
        """Gripper positions, ``(2, 3)`` float32 metres (idle grippers are parked at z = 2 m)."""
        return self.data.mocap_pos[self._grip_mocap].astype(np.float32)

    def set_state(self, vertices: np.ndarray) -> None:
        """Place the cloth at rest at ``vertices`` ``(V, 3)`` metres (e.g. a cached start state)."""
        vertices = np.asarray(vertices, dtype=np.float64)
        if vertices.shape != (self.num_vertices, 3) or not np.isfinite(vertices).all():
            raise ValueError(f"vertices must be finite with shape ({self.num_vertices}, 3), got {vertices.shape}")
        self.reset()
        self.data.qpos[self._dofs] = (vertices - self._rest_pos).ravel()
        mujoco.mj_forward(self.model, self.data)

    def snapshot(self) -> np.ndarray:
        """The full integration state (positions, velocities, warm start, grippers), for `restore`."""
        spec = mujoco.mjtState.mjSTATE_INTEGRATION
        state = np.empty(mujoco.mj_stateSize(self.model, spec))
        mujoco.mj_getState(self.model, self.data, state, spec)
        return state

    def restore(self, state: np.ndarray) -> None:
        """Return to a `snapshot` taken while no gripper held the cloth (grippers are left open)."""
        self.release()
        mujoco.mj_setState(self.model, self.data, state, mujoco.mjtState.mjSTATE_INTEGRATION)
        self.data.eq_active[self._grasp_eq.ravel()] = 0
        mujoco.mj_forward(self.model, self.data)

    # ------------------------------------------------------------------ actions
    def reset(self) -> None:
        """Flat cloth at rest on the table, grippers parked and open."""
        mujoco.mj_resetData(self.model, self.data)
        self.data.eq_active[self._grasp_eq.ravel()] = 0
        for g in range(NUM_GRIPPERS):
            self.data.mocap_pos[self._grip_mocap[g]] = (0.0, 0.0, PARK_Z)
        self.grasped = [np.zeros(0, dtype=np.int64) for _ in range(NUM_GRIPPERS)]
        self._update_noslip()
        mujoco.mj_forward(self.model, self.data)

    def vertex_at(self, xy: ArrayLike, layer: float | None = None) -> int:
        """The grasp vertex for a world (x, y) point (m): `clothlift.core.grasp.grasp_vertex` within
        ``grasp_radius`` (the top-most vertex there; with ``layer`` (m), the nearest of the top layer)."""
        return grasp_vertex(self.vertices(), xy, self.cloth.grasp_radius, layer)

    def grid_neighbours(self, vertex: int) -> np.ndarray:
        """The vertex and its (up to 8) grid neighbours, ``(K,)`` int64 indices."""
        n = self.cloth.grid_n
        r, c = divmod(vertex, n)
        rows = np.arange(max(r - 1, 0), min(r + 2, n))
        cols = np.arange(max(c - 1, 0), min(c + 2, n))
        ids = (rows[:, None] * n + cols[None, :]).ravel()
        return np.concatenate([[vertex], ids[ids != vertex]]).astype(np.int64)

    def grasp(self, gripper: int, xy: ArrayLike) -> int:
        """Close ``gripper`` on the cloth at world point ``xy`` (m); return the grasped vertex.

        The gripper moves to the grasp vertex (see `vertex_at`) and holds it and its grid neighbours at
        their current offsets, like a pinch of fabric.
        """
        return self.grasp_vertex(gripper, self.vertex_at(xy))

    def grasp_vertex(self, gripper: int, vertex: int) -> int:
        """Close ``gripper`` on vertex ``vertex`` and its grid neighbours (see `grasp`); return ``vertex``."""
        self._check_gripper(gripper)
        if not 0 <= vertex < self.num_vertices:
            raise ValueError(f"vertex must be in [0, {self.num_vertices}), got {vertex}")
        self.release(gripper)
        held = self.grid_neighbours(vertex)
        v = self.vertices().astype(np.float64)
        centre = v[vertex]
        self.data.mocap_pos[self._grip_mocap[gripper]] = centre
        for slot, vid in enumerate(held):
            eq = self._grasp_eq[gripper, slot]
            self.model.eq_obj2id[eq] = self._vertex_bodies[vid]
            self.model.eq_data[eq, :] = 0.0
            self.model.eq_data[eq, 0:3] = v[vid] - centre  # anchor in the gripper frame (no rotation)
            self.data.eq_active[eq] = 1
        self.grasped[gripper] = held
        self._update_noslip()
        mujoco.mj_forward(self.model, self.data)
        return vertex

    def release(self, gripper: int | None = None) -> None:
        """Open one gripper (or both) and park it above the camera."""
        for g in range(NUM_GRIPPERS) if gripper is None else [gripper]:
            self._check_gripper(g)
            self.data.eq_active[self._grasp_eq[g]] = 0
            self.grasped[g] = np.zeros(0, dtype=np.int64)
            self.data.mocap_pos[self._grip_mocap[g]] = (0.0, 0.0, PARK_Z)
        self._update_noslip()

    def _update_noslip(self) -> None:
        # Noslip makes friction hard. On a cloth held by a gripper, hard friction against the table or a
        # lower layer out-pulls the (soft) edge constraints and over-stretches the cloth, so it is only
        # used while nothing is held, where it stops a resting pile from creeping.
        self.model.opt.noslip_iterations = 0 if self.holding else self.cloth.noslip_iterations

    def move(self, targets: Mapping[int, ArrayLike], speed: float = 0.5, smooth: bool = False) -> float:
        """Move grippers in straight lines to world targets (m), simultaneously; return the time taken (s).

        Args:
            targets: gripper index -> target ``(3,)`` position; all arrive together.
            speed: the longest path's peak speed (m/s).
            smooth: False: constant ``speed``, starting and stopping at once (the generator's motion);
                True: a minimum-jerk profile (start and stop at rest, peak ``speed``, mean
                ``speed / 1.875``), which swings the hanging cloth less.
        """
        if speed <= 0:
            raise ValueError(f"speed must be positive, got {speed}")
        starts = {g: self.data.mocap_pos[self._grip_mocap[g]].copy() for g in targets}
        ends = {g: np.asarray(t, dtype=np.float64).reshape(3) for g, t in targets.items()}
        length = max((np.linalg.norm(ends[g] - starts[g]) for g in targets), default=0.0)
        duration = length / speed * (1.875 if smooth else 1.0)
        steps = max(1, int(np.ceil(duration / self.cloth.timestep)))
        for k in range(1, steps + 1):
            s = k / steps
            progress = 10 * s**3 - 15 * s**4 + 6 * s**5 if smooth else s
            for g in targets:
                self.data.mocap_pos[self._grip_mocap[g]] = starts[g] + (ends[g] - starts[g]) * progress
            self.step()
        return steps * self.cloth.timestep

    def follow(self, paths: dict[int, Callable[[float], np.ndarray]], duration: float) -> float:
        """Move grippers along paths ``path(s) -> (3,)`` world position (m), ``s`` from 0 to 1 on a minimum-jerk
        profile over ``duration`` (s), all together; return the time taken (s)."""
        steps = max(1, int(np.ceil(duration / self.cloth.timestep)))
        for k in range(1, steps + 1):
            u = k / steps
            progress = 10 * u**3 - 15 * u**4 + 6 * u**5
            for g, path in paths.items():
                self.data.mocap_pos[self._grip_mocap[g]] = path(progress)
            self.step()
        return steps * self.cloth.timestep

    def hold(self, duration: float) -> None:
        """Simulate ``duration`` seconds without moving the grippers."""
        self.step(int(round(duration / self.cloth.timestep)))

    def settle(self, max_time: float = 2.0, speed_tol: float = 0.02, window: float = 0.1,
               noslip_speed: float = 0.3) -> float:
        """Simulate until the cloth is at rest, or ``max_time`` (s) passed.

        At rest means no vertex moved more than ``speed_tol * window`` (m) over the last ``window``
        seconds (a mean speed below ``speed_tol`` m/s; instantaneous contact jitter does not count).

        Noslip (hard friction, `ClothConfig.noslip_iterations`) stays off while the cloth falls or slides:
        until a window in which no vertex moved faster than ``noslip_speed`` m/s on average. Its hard
        friction would pin the part that lands first while the rest still moves and pull edges long
        (`docs/experiments.md`, "Physics and material"), and noslip steps cost more (Newton needs about
        twice the iterations after a noslip pass). From that window on it stays on, so a resting pile does
        not creep, and the cloth is only called at rest in a window with noslip on.

        Returns:
            The simulated time it took (s); ``max_time`` means the cap was hit.
        """
        steps = max(1, int(round(window / self.cloth.timestep)))
        elapsed, before = 0.0, self.vertices()
        sliding = not self.holding
        try:
            while elapsed < max_time - 1e-9:
                if sliding:
                    self.model.opt.noslip_iterations = 0
                else:
                    self._update_noslip()
                self.step(steps)
                elapsed += steps * self.cloth.timestep
                now = self.vertices()
                moved = float(np.abs(now - before).max())
                if not sliding and moved < speed_tol * window:
                    break
                sliding = sliding and moved > noslip_speed * window
                before = now
        finally:
            self._update_noslip()
        return elapsed

    def max_vertex_speed(self) -> float:
        return float(np.abs(self.data.qvel[self._dofs]).reshape(-1, 3).max(axis=0).max())

    def step(self, n: int = 1) -> None:
        """Advance ``n`` physics steps of ``timestep``; raise `SimulationUnstableError` if the state blows up.

        While a gripper holds a cloth without bending, on the stretch-elastic twin model at one step each
        (`ClothConfig.held_young`); otherwise each step in `ClothConfig.substeps` substeps (``held_substeps``
        while held, ``bending_substeps`` and the plate's for a cloth with bending), each with the timestep and
        the edge and grasp time constants divided by their count."""
        k = self.cloth.substeps(self.holding)
        try:
            if self._held_model is not None and self.holding:
                self._step_held(n)
            elif k > 1:
                m = self.model
                m.opt.timestep, m.eq_solref[:, 0] = self.cloth.timestep / k, self._eq_timeconst / k
                try:
                    mujoco.mj_step(m, self.data, n * k)
                finally:
                    m.opt.timestep, m.eq_solref[:, 0] = self.cloth.timestep, self._eq_timeconst
            else:
                mujoco.mj_step(self.model, self.data, n)
        except mujoco.FatalError as err:  # e.g. more contacts than the arena holds
            raise SimulationUnstableError(f"MuJoCo stopped at t={self.time:.3f} s: {err}") from err
        self.steps_taken += n
        self.check_stable()

    def _step_held(self, n: int) -> None:
        # The twin has the same bodies, joints and grasp equalities; it takes the whole integration state (warm
        # start included, so a step depends on the scene's state alone) and gives it back.
        twin, twin_data, data = self._held_model, self._held_data, self.data
        assert twin is not None
        twin_data.time = data.time
        for name in ("qpos", "qvel", "qacc_warmstart", "mocap_pos", "mocap_quat"):
            getattr(twin_data, name)[:] = getattr(data, name)
        twin.eq_obj2id[self._held_eq] = self.model.eq_obj2id[self._grasp_eq]
        twin.eq_data[self._held_eq] = self.model.eq_data[self._grasp_eq]
        twin_data.eq_active[self._held_eq] = data.eq_active[self._grasp_eq]
        mujoco.mj_step(twin, twin_data, n)
        data.time = twin_data.time
        for name in ("qpos", "qvel", "qacc_warmstart"):
            getattr(data, name)[:] = getattr(twin_data, name)
        mujoco.mj_kinematics(self.model, data)  # body and flex positions, as a render or a reader of data expects
        mujoco.mj_flex(self.model, data)

    def check_stable(self) -> None:
        """Raise `SimulationUnstableError` for NaN/inf state or a vertex faster than ``max_speed``."""
        qvel = self.data.qvel[self._dofs]
        if not (np.isfinite(self.data.qpos).all() and np.isfinite(qvel).all()):
            raise SimulationUnstableError(f"cloth state became NaN/inf at t={self.time:.3f} s")
        top = float(np.abs(qvel).max())
        if top > self.cloth.max_speed:
            raise SimulationUnstableError(
                f"a cloth vertex moves at {top:.1f} m/s at t={self.time:.3f} s (limit {self.cloth.max_speed} "
                "m/s): the simulation is exploding; lower the timestep or gripper speed")

    def _check_gripper(self, gripper: int) -> None:
        if gripper not in range(NUM_GRIPPERS):
            raise ValueError(f"gripper must be 0 or 1, got {gripper}")

    # ------------------------------------------------------------------ diagnostics
    def edge_stretch(self) -> np.ndarray:
        """Length / rest length of every edge of the flex (MuJoCo's own edge list), ``(E,)``."""
        v = self.vertices()
        a, b = self._edges[:, 0], self._edges[:, 1]
        return np.linalg.norm(v[a] - v[b], axis=1) / self._edge_rest
