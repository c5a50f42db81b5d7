"""Immersed boundary: Kajishima's solid-volume-weighted direct forcing on the true particle shape."""

from .forcing import direct_forcing, enclosed_momentum, moments, rigid_velocity
from .geometry import Geometry
from .volume_fraction import IbmStatic, component_boxes, gather, local_box, particle_volume, scatter, solid_fraction

__all__ = [
    "Geometry",
    "IbmStatic",
    "component_boxes",
    "local_box",
    "scatter",
    "gather",
    "solid_fraction",
    "particle_volume",
    "direct_forcing",
    "enclosed_momentum",
    "moments",
    "rigid_velocity",
]
