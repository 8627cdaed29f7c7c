"""Granular materials as data: one YAML file each under ``conf/material/`` (``material=sand``).

A material gives the simulated particle (radius, density), the bulk packing fraction used to
turn a bulk volume into a particle count, the friction coefficients of the position-level
friction model and the shock-propagation strength, and the physical angle-of-repose range (with
its source) that :mod:`sandsim.validate` checks the calibration against.
"""

from __future__ import annotations

from dataclasses import dataclass, fields
from pathlib import Path

__all__ = ["Material", "load_material", "material_names", "MATERIAL_DIR"]

#: Where the material files live.
MATERIAL_DIR = Path(__file__).resolve().parents[3] / "conf" / "material"


@dataclass(frozen=True)
class Material:
    """A calibrated granular material.

    Attributes:
        name: the file stem (``sand``).
        radius_m: simulated particle radius r (m); grains are coarse-grained: one simulated
            particle stands for many real grains where the real grain is smaller.
        density_kg_m3: grain density (kg/m^3); PBD needs only mass ratios, so it sets the mass
            reported, not the motion.
        packing_fraction: bulk solid fraction phi of a settled pile (particles per bulk volume
            ``phi / (4/3 pi r^3)``).
        mu_static, mu_kinetic: particle-particle friction (Macklin et al. 2014, eqs. 23-24).
        ground_mu_static, ground_mu_kinetic: particle-table friction.
        tool_mu_static, tool_mu_kinetic: particle-spatula friction.
        wall_mu_static, wall_mu_kinetic: particle-wall friction.
        shock_k: shock-propagation strength k, per particle diameter of height (mass scaling
            ``exp(-k h / d)``); with the friction it sets the slope a pile settles to.
        repose_deg: the physical angle-of-repose range ``[low, high]`` (degrees) it is calibrated to.
        repose_source: where that range comes from.
        description: one line.
    """

    name: str
    radius_m: float
    density_kg_m3: float
    packing_fraction: float
    mu_static: float
    mu_kinetic: float
    ground_mu_static: float
    ground_mu_kinetic: float
    tool_mu_static: float
    tool_mu_kinetic: float
    wall_mu_static: float
    wall_mu_kinetic: float
    shock_k: float
    repose_deg: tuple[float, float]
    repose_source: str = ""
    description: str = ""

    def __post_init__(self) -> None:
        where = f"material {self.name!r}"
        if not (0 < self.radius_m < 0.05):
            raise ValueError(f"{where}: radius_m={self.radius_m!r} must be in (0, 0.05) m")
        if not self.density_kg_m3 > 0:
            raise ValueError(f"{where}: density_kg_m3 must be positive")
        if not (0.3 <= self.packing_fraction <= 0.74):
            raise ValueError(f"{where}: packing_fraction={self.packing_fraction!r} must be in [0.3, 0.74]")
        for f in ("mu_static", "mu_kinetic", "ground_mu_static", "ground_mu_kinetic", "tool_mu_static",
                  "tool_mu_kinetic", "wall_mu_static", "wall_mu_kinetic", "shock_k"):
            if not getattr(self, f) >= 0:
                raise ValueError(f"{where}: {f} must be non-negative, got {getattr(self, f)!r}")
        lo, hi = (float(a) for a in self.repose_deg)
        if not 0 < lo <= hi < 90:
            raise ValueError(f"{where}: repose_deg={self.repose_deg!r} must be [low, high] degrees")
        object.__setattr__(self, "repose_deg", (lo, hi))

    @property
    def diameter_m(self) -> float:
        return 2.0 * self.radius_m

    @property
    def particle_volume_m3(self) -> float:
        return 4.0 / 3.0 * 3.141592653589793 * self.radius_m**3

    @property
    def particle_mass_kg(self) -> float:
        return self.density_kg_m3 * self.particle_volume_m3

    def particles_for_volume(self, bulk_volume_m3: float) -> int:
        """Particle count of ``bulk_volume_m3`` of settled material: ``phi V / (4/3 pi r^3)``."""
        return int(round(self.packing_fraction * bulk_volume_m3 / self.particle_volume_m3))

    @classmethod
    def from_dict(cls, d: dict, name: str | None = None) -> "Material":
        d = dict(d)
        d.pop("_target_", None)
        if name is not None:
            d.setdefault("name", name)
        known = {f.name for f in fields(cls)}
        unknown = sorted(set(d) - known)
        if unknown:
            raise ValueError(f"material {d.get('name')!r}: unknown keys {unknown}; known: {sorted(known)}")
        d["repose_deg"] = tuple(d.get("repose_deg", ()))
        return cls(**d)


def material_names() -> list[str]:
    """The materials shipped in ``conf/material/``."""
    return sorted(p.stem for p in MATERIAL_DIR.glob("*.yaml"))


def load_material(name_or_cfg) -> Material:
    """A :class:`Material` from its name (``"sand"``), a YAML path, a mapping or a Hydra node."""
    if isinstance(name_or_cfg, Material):
        return name_or_cfg
    if isinstance(name_or_cfg, (str, Path)):
        path = Path(name_or_cfg)
        if path.suffix != ".yaml":
            path = MATERIAL_DIR / f"{name_or_cfg}.yaml"
        if not path.is_file():
            raise ValueError(f"material={name_or_cfg!r} is not a material; valid: {', '.join(material_names())}")
        from omegaconf import OmegaConf

        return Material.from_dict(OmegaConf.to_container(OmegaConf.load(path), resolve=True), name=path.stem)
    try:
        from omegaconf import DictConfig, OmegaConf

        if isinstance(name_or_cfg, DictConfig):
            name_or_cfg = OmegaConf.to_container(name_or_cfg, resolve=True)
    except ImportError:  # pragma: no cover
        pass
    if isinstance(name_or_cfg, dict):
        return Material.from_dict(name_or_cfg)
    raise TypeError(f"load_material: expected a name, path or mapping, got {type(name_or_cfg).__name__}")
