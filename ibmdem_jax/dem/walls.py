"""Plane walls of the bed's box and the sphere–wall contact geometry.

A wall is a plane through ``point`` with unit ``normal`` pointing into the domain. A sphere of
radius r at x overlaps it by δ = r − (x − point)·normal. The box has walls at x = 0, x = L_x, y = 0,
y = L_y and z = 0; the top z = L_z is open unless the scene closes it.
"""

from __future__ import annotations

import dataclasses


@dataclasses.dataclass(frozen=True)
class Wall:
    name: str
    point: tuple
    normal: tuple


def box_walls(size, top: bool = False, faces: tuple = ("x-", "x+", "y-", "y+", "z-")) -> tuple:
    """The walls of the box [0, size]; ``faces`` selects which faces are walls."""
    lx, ly, lz = map(float, size)
    table = {
        "x-": ((0.0, 0.0, 0.0), (1.0, 0.0, 0.0)),
        "x+": ((lx, 0.0, 0.0), (-1.0, 0.0, 0.0)),
        "y-": ((0.0, 0.0, 0.0), (0.0, 1.0, 0.0)),
        "y+": ((0.0, ly, 0.0), (0.0, -1.0, 0.0)),
        "z-": ((0.0, 0.0, 0.0), (0.0, 0.0, 1.0)),
        "z+": ((0.0, 0.0, lz), (0.0, 0.0, -1.0)),
    }
    names = list(faces) + (["z+"] if top and "z+" not in faces else [])
    return tuple(Wall(n, *table[n]) for n in names)
