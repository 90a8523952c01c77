"""Build the MuJoCo model of the cloth scene from `SceneConfig` and the MJCF template in ``assets/``."""

from __future__ import annotations

from importlib.resources import files
from pathlib import Path
from string import Template

from cloth_env.sim.config import SceneConfig
from cloth_env.sim.gl_backend import ensure_gl_backend

ensure_gl_backend()
import mujoco  # noqa: E402  (the GL backend must be chosen before MuJoCo is imported)

SCENE_TEMPLATE = Path(str(files("clothlift.assets") / "cloth_scene.xml"))
"""The MJCF template (the repository's ``assets/``, installed as ``clothlift.assets``)."""
NUM_GRIPPERS = 2
CLOTH_CONTACT_SOLIMP = (0.95, 0.99, 0.0005)
"""``solimp`` of the cloth's contacts (the template's flexcomp ``<contact>``)."""
GRASP_SLOTS = 9
"""Vertices one gripper can hold: the grasped vertex and its 8 grid neighbours."""
PARK_Z = 2.0
"""Height (m) of an idle gripper: above the camera, so it never appears in the depth image."""


HELD_MEMBRANE_THICKNESS = 0.001
"""Thickness (m) of the stretch-elastic membrane of the held twin model (`ClothConfig.held_young`)."""
HELD_MEMBRANE_DAMPING = 0.001
"""Rayleigh damping (s) of that membrane (MuJoCo's flex elasticity ``damping``)."""


def grasp_equality_name(gripper: int, slot: int) -> str:
    return f"grasp{gripper}_{slot}"


def _fmt(values: tuple[float, ...]) -> str:
    return " ".join(f"{v:g}" for v in values)


def build_scene_xml(config: SceneConfig, held: bool = False) -> str:
    """Return the MJCF text of the scene described by ``config``; ``held``: its twin for held steps, whose edges
    are stretch elasticity (`ClothConfig.held_young`) under the ``discrete`` integrator, without noslip (which
    MuJoCo refuses there, and `ClothSim` keeps off while held) and without edge constraints."""
    cloth, cam = config.cloth, config.camera
    equalities = "\n".join(
        f'    <connect name="{grasp_equality_name(g, s)}" body1="gripper{g}" body2="cloth_0" anchor="0 0 0" '
        f'active="false" solref="{_fmt(cloth.edge_solref)}" solimp="{_fmt(cloth.edge_solimp)}"/>'
        for g in range(NUM_GRIPPERS) for s in range(GRASP_SLOTS))
    # Contacts between stacked layers scale with V: a 21x21 cloth folded in half slowly reaches about 2,400
    # contacts and 10,600 constraint rows, more than a 64 MB arena holds. The arena is reserved, not touched,
    # so a large one costs address space, not memory.
    memory_mb = max(256, cloth.num_vertices // 4)
    elasticity, integrator, noslip = "", "implicitfast", cloth.noslip_iterations
    if held:
        if not cloth.held_elastic:
            raise ValueError("this cloth has no held twin model: it needs held_young set and no bending")
        elasticity = (f'\n      <elasticity young="{cloth.held_young:.9g}" poisson="0" elastic2d="stretch" '
                      f'thickness="{HELD_MEMBRANE_THICKNESS:g}" damping="{HELD_MEMBRANE_DAMPING:g}"/>')
        integrator, noslip = "discrete", 0
    elif cloth.bending > 0:  # MuJoCo integrates flex elasticity explicitly only
        elasticity = (f'\n      <elasticity young="{cloth.young:.9g}" poisson="{cloth.poisson:g}" '
                      f'thickness="{cloth.elastic_thickness:g}" elastic2d="bend"/>')
        integrator = cloth.bending_integrator
    table_friction, table_contact = cloth.friction, ""
    if cloth.table_friction is not None and cloth.table_friction != cloth.friction:
        # MuJoCo mixes two contact partners' friction to the larger one; with priority the table's own is used.
        # Its solref and solimp are then the table's too: set to what the two mixed to before (the means of
        # MuJoCo's geom defaults and the cloth's contact values), so only the friction changes.
        table_friction = cloth.table_friction
        solref = tuple((a + b) / 2 for a, b in zip((0.02, 1.0), cloth.contact_solref, strict=True))
        solimp = tuple((a + b) / 2 for a, b in zip((0.9, 0.95, 0.001), CLOTH_CONTACT_SOLIMP, strict=True))
        table_contact = f' priority="1" solref="{_fmt(solref)}" solimp="{_fmt(solimp)}"'
    fields = dict(
        timestep=f"{cloth.timestep:g}", iterations=cloth.solver_iterations, noslip=noslip,
        edge_equality="false" if held else "true",
        integrator=integrator, elasticity=elasticity, table_friction=f"{table_friction:g}",
        table_contact=table_contact,
        memory=f"{memory_mb}M",
        znear_rel=f"{cam.znear:g}", zfar_rel=f"{cam.zfar:g}",  # relative to statistic extent = 1 m
        offwidth=max(cam.width, 640), offheight=max(cam.height, 480), fovy=f"{cam.fovy_deg:g}",
        table_half=f"{cloth.table_half_size:g}", friction=f"{cloth.friction:g}", cam_pos=_fmt(cam.position),
        park_z=f"{PARK_Z:g}", n=cloth.grid_n, spacing=f"{cloth.spacing:.9g}", radius=f"{cloth.radius:g}",
        mass=f"{cloth.mass:g}", edge_solref=_fmt(cloth.edge_solref), edge_solimp=_fmt(cloth.edge_solimp),
        selfcollide=cloth.selfcollide, contact_solref=_fmt(cloth.contact_solref),
        contact_solimp=_fmt(CLOTH_CONTACT_SOLIMP), grasp_equalities=equalities)
    return Template(SCENE_TEMPLATE.read_text()).substitute(fields)


def build_model(config: SceneConfig, held: bool = False) -> mujoco.MjModel:
    """Compile the scene (``held``: its twin for held steps, see `build_scene_xml`); the flex vertex joints get
    ``config.cloth.vertex_damping``."""
    model = mujoco.MjModel.from_xml_string(build_scene_xml(config, held))
    model.dof_damping[:] = config.cloth.vertex_damping
    return model
