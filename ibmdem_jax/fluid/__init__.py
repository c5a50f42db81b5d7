"""Incompressible gas solver on a MAC grid: AB2 + QUICK predictor, exact FFT/DCT/tridiagonal
projection (CG fallback), boundary kinds static and boundary values as params."""

from .containers import (
    CFL_LIMIT,
    INLET,
    OUTLET,
    PERIODIC,
    SLIP,
    VISCOUS_LIMIT,
    WALL,
    FluidParams,
    FluidState,
    FluidStatic,
    make_params,
)
from .pressure import dct2, idct2, laplacian_centre, make_poisson_solver
from .projection import divergence_face_to_centre, gradient_centre_to_face, project
from .solver import (
    check_state,
    init_state,
    kinetic_energy,
    make_fluid_stages,
    make_fluid_step,
    sample_velocity,
    simulate,
    simulate_until,
)
from .timestep import check_time_step, stability_numbers, time_step

__all__ = [
    "CFL_LIMIT",
    "VISCOUS_LIMIT",
    "PERIODIC",
    "WALL",
    "SLIP",
    "INLET",
    "OUTLET",
    "FluidStatic",
    "FluidParams",
    "FluidState",
    "make_params",
    "make_fluid_step",
    "make_fluid_stages",
    "init_state",
    "sample_velocity",
    "simulate",
    "simulate_until",
    "check_state",
    "check_time_step",
    "kinetic_energy",
    "make_poisson_solver",
    "project",
    "divergence_face_to_centre",
    "gradient_centre_to_face",
    "laplacian_centre",
    "dct2",
    "idct2",
    "stability_numbers",
    "time_step",
]
