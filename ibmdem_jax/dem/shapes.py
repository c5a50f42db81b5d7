"""Particle shapes: the true cylinder (mass, inertia) and its multi-sphere contact templates.

Seed Fig. 3: a cylinder of diameter D and length L is represented for contact detection by a clump
of spheres. Templates (body frame, cylinder axis along z, centre of mass at the origin):

* ``1-sphere``  : a plain sphere of diameter D (for validation; requires L = D semantics of a sphere)
* ``2-sphere``  : two spheres of diameter D at z = ±(L - D)/2 (long cylinders, L ≥ D)
* ``3-sphere``  : three spheres of diameter D at z = 0, ±(L - D)/2 (long cylinders, L ≥ D)
* ``21-sphere`` : the seed's clump for L = D: 7 columns (one on the axis, six on a hexagon of radius
                  D/3) × 3 spheres of diameter D/3 at z = 0, ±D/3, so the clump touches the outer
                  radius (D/3 + D/6 = D/2) and both end faces (D/3 + D/6 = L/2).

Mass and inertia are always those of the *true* body (a solid cylinder or sphere of the given
density), not of the sphere union: I_axial = m D²/8, I_transverse = m (3 D²/4 + L²)/12.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

TEMPLATES = ("1-sphere", "2-sphere", "3-sphere", "21-sphere")


@dataclasses.dataclass(frozen=True)
class Shape:
    """A rigid particle shape (static, hashable). Lengths in m; per-unit-density mass properties.

    ``offsets`` are the contact spheres' centres in the body frame and ``radii`` their radii;
    ``n_parallel`` is the largest number of spheres that can touch one plane at once (it sets the
    stiffest contact, hence the automatic time step).
    """

    kind: str  # "sphere" | "cylinder"
    template: str
    diameter: float
    length: float
    offsets: tuple  # ((x, y, z), ...) body frame
    radii: tuple
    n_parallel: int

    @property
    def n_spheres(self) -> int:
        return len(self.radii)

    @property
    def volume(self) -> float:
        if self.kind == "sphere":
            return math.pi * self.diameter**3 / 6.0
        return math.pi * self.diameter**2 / 4.0 * self.length

    def inertia_per_mass(self) -> np.ndarray:
        """Principal moments of inertia divided by mass, body frame (x, y transverse; z axial)."""
        d, l = self.diameter, self.length
        if self.kind == "sphere":
            i = d * d / 10.0
            return np.array([i, i, i])
        it = (3.0 * d * d / 4.0 + l * l) / 12.0
        return np.array([it, it, d * d / 8.0])

    @property
    def bounding_radius(self) -> float:
        """Radius of the sphere about the centre of mass that encloses every contact sphere."""
        off = np.asarray(self.offsets)
        return float(np.max(np.linalg.norm(off, axis=1) + np.asarray(self.radii)))

    @property
    def max_sphere_radius(self) -> float:
        return float(max(self.radii))

    @property
    def min_sphere_radius(self) -> float:
        return float(min(self.radii))


def _count_parallel(offsets: np.ndarray, radii: np.ndarray) -> int:
    """Largest number of spheres whose surfaces are simultaneously extreme along one direction."""
    dirs = [np.eye(3)[k] * s for k in range(3) for s in (1, -1)]
    c = offsets[:, :2]
    for i in range(len(offsets)):
        for j in range(len(offsets)):
            v = np.array([*(c[i] + c[j]), 0.0])
            if np.linalg.norm(v) > 1e-12:
                dirs.append(v / np.linalg.norm(v))
    best = 1
    for d in dirs:
        support = offsets @ d + radii
        best = max(best, int(np.sum(support > support.max() - 1e-9 * max(1.0, support.max()))))
    return best


def make_shape(kind: str, diameter: float, length: float | None = None, template: str | None = None) -> Shape:
    """Build a :class:`Shape`. ``kind`` is ``sphere`` or ``cylinder``; see module doc for templates."""
    if kind == "sphere":
        template = template or "1-sphere"
        if template != "1-sphere":
            raise ValueError(f"particles.template: a sphere uses '1-sphere', got {template!r}")
        length = diameter
        off = np.zeros((1, 3))
        rad = np.array([diameter / 2.0])
    elif kind == "cylinder":
        if length is None:
            raise ValueError("particles.length is required for a cylinder")
        template = template or "21-sphere"
        r = diameter / 2.0
        if template == "1-sphere":
            raise ValueError("particles.template: '1-sphere' is for shape = 'sphere'")
        if template in ("2-sphere", "3-sphere"):
            if length < diameter:
                raise ValueError(
                    f"particles.template {template!r} needs length >= diameter "
                    f"(got length {length} < diameter {diameter}); use '21-sphere'"
                )
            h = (length - diameter) / 2.0
            zs = [-h, h] if template == "2-sphere" else [-h, 0.0, h]
            off = np.array([[0.0, 0.0, z] for z in zs])
            rad = np.full(len(zs), r)
        elif template == "21-sphere":
            if not math.isclose(length, diameter, rel_tol=1e-9):
                raise ValueError(
                    f"particles.template '21-sphere' is the seed's clump for length == "
                    f"diameter (got length {length}, diameter {diameter})"
                )
            s = diameter / 3.0
            cols = [(0.0, 0.0)] + [(s * math.cos(k * math.pi / 3), s * math.sin(k * math.pi / 3)) for k in range(6)]
            off = np.array([[x, y, z] for (x, y) in cols for z in (-s, 0.0, s)])
            rad = np.full(len(off), s / 2.0)
        else:
            raise ValueError(f"particles.template must be one of {TEMPLATES}, got {template!r}")
    else:
        raise ValueError(f"particles.shape must be 'sphere' or 'cylinder', got {kind!r}")
    return Shape(
        kind=kind,
        template=template,
        diameter=float(diameter),
        length=float(length),
        offsets=tuple(map(tuple, off.tolist())),
        radii=tuple(rad.tolist()),
        n_parallel=_count_parallel(off, rad),
    )
