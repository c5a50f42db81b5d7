"""Running: the one host loop (``loop``), its DEM and coupled models (``dem``, ``coupled``) and batched sweeps (``sweep``)."""
