"""The unresolved (mesoscopic, point-source) CFD-DEM model: ``kernel`` (particle ↔ grid), ``drag``
(closures), ``step`` (the coupled step); its scene builder is ``ibmdem_jax.scene.meso``."""
