"""Drivers of the validation studies (fixed particles, sphere packings, the packed bed); they sit above the physics and import it, never the other way."""
