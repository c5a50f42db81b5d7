"""The unresolved (mesoscopic, point-source) CFD-DEM model: ``kernel`` (particle ↔ grid), ``drag``
(closures), ``step`` (the coupled step), ``scene`` (scene files → containers)."""
