"""Cloth materials and sizes: what a cloth is made of, the ranges the generator draws from, and the cloth they make.

A `Material` is the physics of the cloth's fabric, independent of its size: bending rigidity, areal density,
the two frictions, damping and contact radius. ``material.cloth(side)`` is the `ClothConfig` of a square cloth
of that material and side on the same grid (mass scaled by area). `MaterialRanges` are the ranges a generator
draws a material from (``clothlift generate --material random`` or a JSON file of ranges); `draw_material`
draws one. Lengths that the tasks and the generator use are given for the reference cloth of
`REFERENCE_SIDE` and scale with ``side / REFERENCE_SIDE`` (`size_scale`).
"""

from __future__ import annotations

import json
import math
import os
from dataclasses import asdict, dataclass, fields, replace
from pathlib import Path
from typing import Any

import numpy as np

from cloth_env.sim.config import ClothConfig
from clothlift.core.grid import SIDE_RANGE

REFERENCE_SIDE = 0.5
"""Side (m) of the default cloth, for which every task and generator length is given."""
MATERIAL_KEYS = ("bending", "mass", "table_friction", "self_friction", "damping", "radius")
"""The per-sample material record of a dataset (`material_record`): D (N m), mass (kg), frictions, vertex
damping (N s/m), contact radius (m)."""


def size_scale(side: float) -> float:
    """``side / REFERENCE_SIDE``: the factor every absolute length of the tasks and the generator follows."""
    return float(side) / REFERENCE_SIDE


def check_side(side: float) -> float:
    """``side`` (m) as a float; ValueError naming `SIDE_RANGE` when it lies outside."""
    side = float(side)
    if not SIDE_RANGE[0] <= side <= SIDE_RANGE[1]:
        raise ValueError(f"cloth side {side:g} m is outside {SIDE_RANGE[0]:g} to {SIDE_RANGE[1]:g} m, the sizes "
                         "the 21x21 template and the tasks support")
    return side


@dataclass(frozen=True)
class Material:
    """The fabric of a cloth (SI units). The defaults are the default cloth's: no bending stiffness."""

    bending: float = 0.0
    """Plate bending rigidity D (N m); 0: none (`ClothConfig.bending`)."""
    density: float = 0.4
    """Areal density (kg/m^2): 0.1 kg on the 0.5 m cloth."""
    table_friction: float = 0.8
    """Sliding friction cloth-table."""
    self_friction: float = 0.8
    """Sliding friction cloth-cloth."""
    damping: float = 0.0015
    """Damping (N s/m) of each vertex's slide joints (air drag)."""
    radius: float | None = None
    """Contact radius (m), half a layer's thickness; None: `ClothConfig`'s default for the cloth's spacing."""

    @classmethod
    def of(cls, cloth: ClothConfig) -> Material:
        """The material of ``cloth`` (its density from its mass and side; its contact radius as given)."""
        return cls(bending=cloth.bending, density=cloth.mass / cloth.side ** 2,
                   table_friction=cloth.friction if cloth.table_friction is None else cloth.table_friction,
                   self_friction=cloth.friction, damping=cloth.vertex_damping)

    def cloth(self, side: float = REFERENCE_SIDE, base: ClothConfig | None = None) -> ClothConfig:
        """The `ClothConfig` of a square cloth of this material and ``side`` (m): ``base`` (default
        `ClothConfig()`) with the mass ``density * side^2`` and this material's physics."""
        base = base or ClothConfig()
        same = self.table_friction == self.self_friction
        return replace(base, side=float(side), mass=self.density * float(side) ** 2, radius=self.radius,
                       friction=self.self_friction, table_friction=None if same else self.table_friction,
                       bending=self.bending, vertex_damping=self.damping)


MATERIALS: dict[str, Material] = {
    "default": Material(),
    "soft": Material(bending=1e-6, density=0.15, table_friction=0.6, self_friction=0.6),
    "stiff": Material(bending=1e-3, density=0.6, table_friction=0.9, self_friction=0.9),
}
"""Named materials: the default cloth (no bending stiffness), and the soft (silk-like, D = 1e-6 N m) and stiff
(a stiff towel, D = 1e-3 N m) ends of the default `MaterialRanges`."""


def material_of(spec: str | Material | dict[str, Any] | None) -> Material | None:
    """A `Material` from a name of `MATERIALS`, a dict of its fields or a `Material`; None stays None."""
    if spec is None or isinstance(spec, Material):
        return spec
    if isinstance(spec, dict):
        unknown = sorted(set(spec) - {f.name for f in fields(Material)})
        if unknown:
            raise ValueError(f"material has unknown fields {unknown}; valid fields are "
                             f"{[f.name for f in fields(Material)]}")
        return Material(**spec)
    if spec not in MATERIALS:
        raise ValueError(f"unknown material {spec!r}; valid materials are {sorted(MATERIALS)}, a dict of Material "
                         "fields, or a Material")
    return MATERIALS[spec]


def material_record(cloth: ClothConfig) -> np.ndarray:
    """``(len(MATERIAL_KEYS),)`` float32: the material of ``cloth`` as a dataset records it per sample."""
    table = cloth.friction if cloth.table_friction is None else cloth.table_friction
    return np.array([cloth.bending, cloth.mass, table, cloth.friction, cloth.vertex_damping, cloth.radius],
                    dtype=np.float32)


DENSITY_SPREAD = 0.15
"""How far (a share of its range) a drawn density may lie from the place of the drawn bending rigidity in its
range (`MaterialRanges`)."""


@dataclass(frozen=True)
class MaterialRanges:
    """The ranges a generator draws each sequence's material from: ``(low, high)`` per `Material` field
    (``bending`` log-uniform over D > 0, the others uniform; ``low == high`` fixes a field).

    The density follows the bending rigidity: it is drawn at the place of D in its range, moved by up to
    `DENSITY_SPREAD` of the range either way (reflected at the ends, so each of the two stays uniform over its
    own range). A thicker fabric is both stiffer and heavier (D grows as the cube of the thickness, the density
    linearly), and an explicit plate's stable step shrinks with sqrt(D / density) (`ClothConfig.substeps`): a
    stiff cloth as light as silk would cost the generator the most substeps of all and exists least."""

    bending: tuple[float, float] = (1e-6, 1e-3)
    density: tuple[float, float] = (0.15, 0.6)
    table_friction: tuple[float, float] = (0.5, 1.0)
    self_friction: tuple[float, float] = (0.5, 1.0)
    damping: tuple[float, float] = (0.001, 0.002)

    def __post_init__(self) -> None:
        for f in fields(self):
            value = tuple(float(v) for v in getattr(self, f.name))
            object.__setattr__(self, f.name, value)
            bounds = LIMITS[f.name]
            if len(value) != 2 or not bounds[0] <= value[0] <= value[1] <= bounds[1]:
                raise ValueError(f"material range {f.name} = {list(value)} must be [low, high] with "
                                 f"{bounds[0]:g} <= low <= high <= {bounds[1]:g}")

    def draw(self, rng: np.random.Generator) -> Material:
        """One material, its fields in declaration order (so a seed always gives the same material)."""
        lo, hi = self.bending
        place = float(rng.uniform())
        values = {"bending": math.exp(math.log(lo) + place * (math.log(hi) - math.log(lo)))}
        place = abs(place + float(rng.uniform(-DENSITY_SPREAD, DENSITY_SPREAD)))
        lo, hi = self.density
        values["density"] = lo + (2.0 - place if place > 1.0 else place) * (hi - lo)
        for name in ("table_friction", "self_friction", "damping"):
            lo, hi = getattr(self, name)
            values[name] = float(rng.uniform(lo, hi))
        return Material(**values)

    def to_dict(self) -> dict[str, list[float]]:
        return {k: list(v) for k, v in asdict(self).items()}


LIMITS: dict[str, tuple[float, float]] = {"bending": (1e-7, 1e-3), "density": (0.05, 2.0),
                                          "table_friction": (0.05, 2.0), "self_friction": (0.05, 2.0),
                                          "damping": (1e-4, 1e-2)}
"""The widest ranges the simulator is validated for, per `MaterialRanges` field."""


def material_ranges(spec: str | os.PathLike | dict[str, Any] | MaterialRanges) -> MaterialRanges:
    """`MaterialRanges` from ``"random"`` (the default ranges), a JSON file or a dict of ``[low, high]`` per
    field (fields left out keep the default range); ValueError naming the bad field or file otherwise."""
    if isinstance(spec, MaterialRanges):
        return spec
    if isinstance(spec, dict):
        doc: Any = spec
        where = "material ranges"
    elif str(spec) == "random":
        return MaterialRanges()
    else:
        path = Path(spec)
        if not path.is_file():
            raise ValueError(f"--material {spec}: expected 'random' or a JSON file of ranges, and {path} is no file")
        try:
            doc = json.loads(path.read_text())
        except (json.JSONDecodeError, UnicodeDecodeError) as err:
            raise ValueError(f"material ranges {path} are not valid JSON ({err})") from err
        where = str(path)
    if not isinstance(doc, dict):
        raise ValueError(f"{where} must be a JSON object of [low, high] per field of {list(LIMITS)}")
    unknown = sorted(set(doc) - set(LIMITS))
    if unknown:
        raise ValueError(f"{where} has unknown fields {unknown}; valid fields are {list(LIMITS)}")
    try:
        return MaterialRanges(**{k: tuple(v) for k, v in doc.items()})
    except TypeError as err:
        raise ValueError(f"{where}: every field must be a list [low, high] ({err})") from err


def parse_side_range(text: str | tuple[float, float]) -> tuple[float, float]:
    """``"MIN:MAX"`` (or one side ``"S"``) in metres -> ``(min, max)``, each within `SIDE_RANGE`; ValueError
    naming the range or the conflict otherwise."""
    if isinstance(text, tuple):
        low, high = (float(v) for v in text)
    else:
        parts = str(text).split(":")
        try:
            values = [float(p) for p in parts]
        except ValueError as err:
            raise ValueError(f"--cloth-side expects MIN:MAX in metres, e.g. 0.25:0.6, got {text!r}") from err
        if len(values) not in (1, 2):
            raise ValueError(f"--cloth-side expects MIN:MAX in metres, e.g. 0.25:0.6, got {text!r}")
        low, high = values[0], values[-1]
    if low > high:
        raise ValueError(f"--cloth-side {low:g}:{high:g}: MIN is greater than MAX")
    check_side(low)
    check_side(high)
    return low, high
