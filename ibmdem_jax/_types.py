"""Shape aliases used across the package (jaxtyping)."""

from jaxtyping import Array, Bool, Float, Int

Scalar = Float[Array, ""]
Vec3 = Float[Array, "3"]
Positions = Float[Array, "n 3"]
Quaternions = Float[Array, "n 4"]
BodyIds = Int[Array, "s"]

__all__ = ["Array", "Bool", "Float", "Int", "Scalar", "Vec3", "Positions", "Quaternions", "BodyIds"]
