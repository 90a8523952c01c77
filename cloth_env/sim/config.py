"""Configuration dataclasses for the cloth scene, the simulator and the depth camera.

All lengths are metres, times seconds, masses kilograms. The world frame has the table top at z = 0,
z up, and the flat cloth centred at the origin.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from typing import Any

import numpy as np

BENDING_STABLE = (0.025, 7e-4 / 0.4, 0.0025)
"""``(spacing m, D / areal density, step s)`` of a cloth with bending measured stable in the generator's
motions (0.5 m, 21x21, D = 7e-4 N m at 0.4 kg/m^2, Euler at 2.5 ms): `ClothConfig.substeps` scales from it."""


@dataclass(frozen=True)
class ClothConfig:
    """The cloth, the table, the grippers and the physics options.

    Material choice (the thesis' Blender cloth has no one-to-one MuJoCo mapping): the cloth is a
    `flexcomp` grid whose edges are *equality constraints* (near-inextensible, like woven cotton: the
    thesis' tension/compression stiffness 10 is high for Blender), made stiff with ``edge_solref`` so
    that a cloth hanging from one vertex stretches < 10 %. Bending is soft: it comes only from the
    contact thickness (``radius``) and edge constraints, which gives the sharp wrinkles and folds of a
    thin garment. Self-collision is on (``selfcollide="auto"``) so folded layers stack. Air and
    internal damping come from ``vertex_damping`` on every vertex joint.
    """

    grid_n: int = 21
    """Vertices per side of the square grid (the thesis uses 51)."""
    side: float = 0.5
    """Side length of the square cloth (m)."""
    mass: float = 0.1
    """Total cloth mass (kg), split evenly over the vertices."""
    radius: float | None = None
    """Flex collision radius (m): half the thickness of a cloth layer for contacts and rendering.
    None: 0.004 m, capped at 20 % of the edge length (0.002 m at 51x51), so that non-adjacent
    elements of a flat cloth are not in contact."""
    friction: float = 0.8
    """Sliding friction coefficient cloth-cloth, and cloth-table unless ``table_friction`` is set."""
    table_friction: float | None = None
    """Sliding friction coefficient cloth-table; None: ``friction``. Set, the table's contacts take priority
    over the cloth's (MuJoCo would use the larger of two frictions), with the contact softness the two mixed
    to before."""
    bending: float = 0.0
    """Plate bending rigidity D (N m) of the cloth; 0 (the default): none, so folds are as sharp as the contact
    radius allows. Otherwise MuJoCo's flex elasticity in bending only (``elastic2d="bend"``) with Young's
    modulus E = 12 D (1 - nu^2) / t^3, t = ``elastic_thickness`` and nu = ``poisson``. MuJoCo integrates flex
    elasticity explicitly, so a cloth with bending steps with ``bending_integrator`` in ``bending_substeps``
    substeps a ``timestep`` (`substeps`)."""
    elastic_thickness: float = 0.002
    """Thickness t (m) in the plate rigidity formula of ``bending``; apart from the contact ``radius``."""
    poisson: float = 0.3
    """Poisson's ratio nu of the bending elasticity."""
    bending_integrator: str = "Euler"
    """MuJoCo integrator of a cloth with ``bending`` > 0 (``implicitfast`` refuses flex elasticity)."""
    bending_substeps: int = 1
    """The fewest physics substeps a ``timestep`` of a cloth with ``bending`` > 0 while no gripper holds it:
    explicit bending needs more of them for a stiffer, lighter or finer cloth (`substeps`)."""
    fine_spacing: float = 0.0175
    """Edge length (m) below which a cloth takes ``fine_substeps`` while no gripper holds it, at the 5 ms step
    (times (timestep / 5 ms)^2 at another: the stretch goes as the step squared over the edge length). Shorter
    edges stretch more at the same step (a 0.25 m soft cloth at one substep settled with its longest edge at
    1.055x rest at the median, a 0.5 m one at 1.029x), so cloths under 0.35 m at 21x21 step twice."""
    fine_substeps: int = 2
    """Physics substeps a ``timestep`` of a cloth finer than ``fine_spacing`` while no gripper holds it."""
    edge_solref: tuple[float, float] = (0.01, 1.0)
    """MuJoCo ``solref`` (time constant s, damping ratio) of the edge equality constraints: 2x the
    time step, the stiffest MuJoCo allows; softer edges over-stretch under a one-point grasp."""
    edge_solimp: tuple[float, float, float] = (0.99, 0.999, 0.001)
    """MuJoCo ``solimp`` of the edge constraints (near-hard)."""
    contact_solref: tuple[float, float] = (0.01, 1.0)
    """MuJoCo ``solref`` of cloth contacts (table and self)."""
    vertex_damping: float = 0.0015
    """Damping (N s/m) of each vertex's slide joints (air drag): a falling spread cloth of the default
    mass reaches about 1.5 m/s."""
    selfcollide: str = "auto"
    """Flex self-collision midphase: ``auto`` (MuJoCo's choice), ``bvh``, ``sap`` or ``narrow``. Always on: a
    crumpled cloth without it passes through itself."""
    timestep: float = 0.005
    """Physics time step (s); a longer step lets settled heaps stretch their edges more (the step sweep in
    `docs/experiments.md`, "Physics and material")."""
    held_plate_substeps: int = 1
    """Substeps added while held to a cloth whose bending plate needs more than one (`substeps`). Records
    written without this field held such cloths at their plate's substeps (`generator_from_dict` reads them so)."""
    held_substeps: int = 2
    """Physics substeps per ``timestep`` while a gripper holds a cloth on its equality edges (``held_young``
    None, or a cloth with ``bending``), each with the timestep and the
    edge and grasp ``solref`` time constants divided by this (MuJoCo allows a time constant down to two
    timesteps, so a shorter step is what makes the edges stiffer). A fold that pulls free of the pile or
    the table mid-lift jerks the hanging cloth; two substeps keep held edges within 1.10x rest where one
    does not (`docs/results.md`, held stretch)."""
    held_young: float | None = None
    """None (the default): a held cloth keeps its equality edges, in ``held_substeps``. Set, the Young's modulus
    (Pa) of a stretch-elastic membrane `scene.HELD_MEMBRANE_THICKNESS` thick that holds the edges instead while a
    gripper holds a cloth without bending: `ClothSim` steps a twin model whose edges are this elasticity under
    MuJoCo's implicit ``discrete`` integrator, at one step a ``timestep`` with no edge constraint rows, and hands
    the state back to the equality-edge model when the cloth is let go. At 8.5e5 Pa generation is 1.15x faster and
    a flatten step 1.6x, the settled states' median statistics stay within 5 % and no held edge passes 1.10x,
    but the scripted fold succeeds in 64 % of the evaluation episodes against 92 % (`docs/results.md`, "Held
    edges as stretch elasticity"): an option for generation, not the tasks' physics."""
    solver_iterations: int = 30
    """Newton solver iterations cap per step (it converges in about 5)."""
    noslip_iterations: int = 5
    """MuJoCo noslip iterations while no gripper holds the cloth: without them soft friction lets a folded
    cloth creep for seconds. Off while the cloth is held (see `ClothSim`), where their hard friction would
    pull against the edge constraints and over-stretch the cloth, and while a released cloth still falls
    or slides (`ClothSim.settle`), for the same reason."""
    table_half_size: float = 1.0
    """Half side of the square table top (m), as rendered (the plane collides everywhere). Wide enough
    that every pixel of the default camera, and of wider render views, sees the table."""
    grasp_radius: float = 0.03
    """Horizontal radius (m) around a pick point in which the top-most vertex is grasped."""
    max_speed: float = 10.0
    """A vertex faster than this (m/s) marks the simulation as numerically unstable."""

    def __post_init__(self) -> None:
        if self.grid_n < 3:
            raise ValueError(f"grid_n must be at least 3, got {self.grid_n}")
        radius = self.radius
        if radius is None:
            radius = min(0.004, 0.2 * self.spacing)
            object.__setattr__(self, "radius", radius)
        if self.side <= 0 or self.mass <= 0 or radius <= 0 or self.timestep <= 0:
            raise ValueError("side, mass, radius and timestep must be positive")
        if min(self.held_substeps, self.bending_substeps, self.fine_substeps) < 1:
            raise ValueError(f"held_substeps, bending_substeps and fine_substeps must be at least 1, got "
                             f"{self.held_substeps}, {self.bending_substeps}, {self.fine_substeps}")
        if self.held_young is not None and not self.held_young > 0:
            raise ValueError(f"held_young must be a positive Young's modulus (Pa) or None, got {self.held_young}")
        if self.bending < 0 or self.elastic_thickness <= 0 or not 0 <= self.poisson < 0.5:
            raise ValueError(f"need bending >= 0 N m, elastic_thickness > 0 m and 0 <= poisson < 0.5, got "
                             f"{self.bending}, {self.elastic_thickness}, {self.poisson}")
        if self.friction < 0 or (self.table_friction is not None and self.table_friction < 0):
            raise ValueError(f"frictions must be >= 0, got {self.friction}, {self.table_friction}")
        if self.bending_integrator not in ("Euler", "RK4"):
            raise ValueError(f"bending_integrator must be Euler or RK4, got {self.bending_integrator!r}")
        if self.selfcollide not in ("auto", "bvh", "sap", "narrow"):
            raise ValueError(f"selfcollide must be auto|bvh|sap|narrow, got {self.selfcollide!r}")

    @property
    def spacing(self) -> float:
        """Rest length of a grid edge (m)."""
        return self.side / (self.grid_n - 1)

    @property
    def num_vertices(self) -> int:
        return self.grid_n * self.grid_n

    @property
    def held_elastic(self) -> bool:
        """Whether held steps run on the stretch-elastic twin model (``held_young``; a cloth without bending)."""
        return self.held_young is not None and self.bending <= 0

    @property
    def young(self) -> float:
        """Young's modulus (Pa) of the bending elasticity: E = 12 D (1 - nu^2) / t^3 (0 without bending)."""
        return 12.0 * self.bending * (1.0 - self.poisson ** 2) / self.elastic_thickness ** 3

    def substeps(self, holding: bool) -> int:
        """Physics substeps a ``timestep``: while a gripper holds the cloth 1 on the stretch-elastic twin model
        (`held_elastic`), else ``held_substeps``; 1 otherwise
        (``fine_substeps`` for a cloth finer than ``fine_spacing``); for a cloth with bending at least
        ``bending_substeps`` unheld, and as many as an explicit plate's stability needs: its highest bending
        frequency grows as sqrt(D / density) / spacing^2, so the step shrinks with it, from the reference of
        `BENDING_STABLE` (a stiff 0.5 m cloth stable at 2.5 ms). While held, a plate that needs more than one
        substep takes ``held_plate_substeps`` more than it needs: a stiff fold that pulls free springs harder, and
        at its plate's two substeps a stiff 0.6 m cloth's held edges reached 1.15x rest (`docs/results.md`,
        "Materials and sizes")."""
        fine = self.spacing < self.fine_spacing * (self.timestep / 0.005) ** 2
        if holding and self.held_elastic:
            return 1
        least = self.held_substeps if holding else self.fine_substeps if fine else 1
        if self.bending > 0 and not holding:
            least = max(least, self.bending_substeps)
        if self.bending <= 0:
            return least
        spacing, d_over_rho, step = BENDING_STABLE
        density = self.mass / self.side ** 2
        need = (spacing / self.spacing) ** 2 * (self.bending / density / d_over_rho) ** 0.5 * self.timestep / step
        plate = int(np.ceil(need - 1e-9))
        return max(least, plate + self.held_plate_substeps if holding and plate > 1 else plate)


@dataclass(frozen=True)
class CameraConfig:
    """A pinhole depth camera looking straight down at the table.

    The camera sits at ``(0, 0, height)`` and looks along -z; image rows run along world -y... see
    `cloth_env.sim.camera.DepthCamera` for the exact pixel-to-world convention.
    """

    width: int = 128
    """Image width (pixels)."""
    height: int = 128
    """Image height (pixels)."""
    fovy_deg: float = 45.0
    """Vertical field of view (degrees); pixels are square."""
    position: tuple[float, float, float] = (0.0, 0.0, 1.4)
    """Camera position in the world frame (m). At 1.4 m a 45 degree view covers the table top (1.16 m
    across) and 55 pixels span the flat cloth at 128x128; from much nearer, tall heaps near the workspace
    edge, seen in perspective, leave the image (`docs/experiments.md`, "Physics and material")."""
    znear: float = 0.2
    """Near clipping distance (m)."""
    zfar: float = 3.0
    """Far clipping distance (m): the depth of pixels that see nothing."""

    def __post_init__(self) -> None:
        if self.width < 8 or self.height < 8:
            raise ValueError(f"image must be at least 8x8 pixels, got {self.width}x{self.height}")
        if not 1.0 < self.fovy_deg < 170.0:
            raise ValueError(f"fovy_deg must be in (1, 170), got {self.fovy_deg}")
        if not 0 < self.znear < self.zfar:
            raise ValueError("need 0 < znear < zfar")


@dataclass(frozen=True)
class SceneConfig:
    """Cloth plus camera: everything needed to build the MuJoCo model."""

    cloth: ClothConfig = field(default_factory=ClothConfig)
    camera: CameraConfig = field(default_factory=CameraConfig)


SCENE_PRESETS = ("default", "thesis")
"""The scene presets of `scene_preset` (``clothlift generate --scene``)."""


def scene_preset(name: str = "default") -> SceneConfig:
    """``default``: 21x21 cloth, 5 ms step, 128x128 depth. ``thesis``: 51x51 cloth (2601 vertices) with
    a 2.5 ms step and edge ``solref`` 5 ms (finer edges need a finer step to stay within 10 %
    stretch), 1080x1080 depth."""
    if name == "default":
        return SceneConfig()
    if name == "thesis":
        return SceneConfig(cloth=ClothConfig(grid_n=51, timestep=0.0025, edge_solref=(0.005, 1.0)),
                           camera=CameraConfig(width=1080, height=1080))
    raise ValueError(f"unknown scene preset {name!r}; valid presets are {SCENE_PRESETS}")


def tuples_from_lists(d: dict[str, Any]) -> dict[str, Any]:
    """``d`` with its list values as tuples (a dataclass's JSON form back to its field types)."""
    return {k: tuple(v) if isinstance(v, list) else v for k, v in d.items()}


def scene_from_dict(d: dict[str, Any]) -> SceneConfig:
    """A `SceneConfig` from its ``dataclasses.asdict`` / JSON form (``{"cloth": {...}, "camera": {...}}``)."""
    unknown = sorted(set(d) - {"cloth", "camera"})
    if unknown:
        raise ValueError(f"scene has unknown keys {unknown}; valid keys are ['camera', 'cloth']")
    return SceneConfig(cloth=ClothConfig(**tuples_from_lists(d.get("cloth", {}))),
                       camera=CameraConfig(**tuples_from_lists(d.get("camera", {}))))
