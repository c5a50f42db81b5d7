"""Scenes: the key schema, building a scene's containers from a table or file (DEM and coupled), and the HDF5 run file."""
