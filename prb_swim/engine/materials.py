"""A small library of the seed papers' materials.

Every entry gives Young's modulus E [Pa], Poisson ratio nu [-] and density rho [kg/m^3]; the shear
modulus is G = E / (2 (1 + nu)) unless a spec gives it. Sources are in ``source``; figures not stated
by a paper are marked as typical values.
"""
from __future__ import annotations

from dataclasses import dataclass


@dataclass(frozen=True)
class Material:
    """An isotropic linear-elastic material.

    Attributes:
        youngs_modulus: E [Pa].
        shear_modulus: G [Pa].
        density: rho [kg/m^3].
        name: library name, or "" for a spec-defined material.
        source: where the figures come from.
    """

    youngs_modulus: float
    shear_modulus: float
    density: float
    name: str = ""
    source: str = ""


def _lib(name, e, nu, rho, source):
    return Material(youngs_modulus=e, shear_modulus=e / (2.0 * (1.0 + nu)), density=rho,
                    name=name, source=source)


# Silicones are nearly incompressible (nu ~ 0.49); ABS and glass-fibre laminates ~ 0.35 and ~ 0.15.
LIBRARY: dict[str, Material] = {m.name: m for m in (
    _lib("Dragon Skin 30", 592.95e3, 0.49, 1080.0, "001 Table I (100% modulus); nu typical"),
    _lib("Mold Star 30", 661.90e3, 0.49, 1121.0, "001 Table I (100% modulus); nu typical"),
    _lib("Smooth-Sil 940", 1378.95e3, 0.49, 1183.0, "001 Table I (100% modulus); nu typical"),
    _lib("ABS", 1.681e9, 0.35, 1050.0, "001 Table I; nu typical"),
    _lib("EcoFlex 00-30", 0.125e6, 0.49, 1065.02, "002 Sec. 3.1; nu typical"),
    _lib("Fiberglass", 2.0e10, 0.15, 1235.0,
         "density 003 Table 1; E and nu typical of a glass-fibre laminate (not stated in 003)"),
    _lib("Steel", 2.0e11, 0.30, 7850.0, "typical structural steel"),
)}


def lookup(name: str) -> Material:
    """Return the library material called ``name`` (case-insensitive).

    Raises:
        KeyError: with the known names, if there is no such material.
    """
    for key, mat in LIBRARY.items():
        if key.lower() == name.strip().lower():
            return mat
    raise KeyError(f"unknown material {name!r}; known: {', '.join(sorted(LIBRARY))}")
