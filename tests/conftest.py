"""Shared test settings: headless plotting; the library itself sets no global jax config."""
import os

os.environ.setdefault("MPLBACKEND", "Agg")
