"""ibmdem-jax: differentiable particle-resolved gas–solid flow (IBM-DEM) in JAX."""
__version__ = "0.1.0"
