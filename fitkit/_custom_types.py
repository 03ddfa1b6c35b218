"""Array type aliases used across fitkit (fixed dimension names, as in optimistix)."""

from typing import TypeAlias

from jaxtyping import Array, ArrayLike, Float

Scalar: TypeAlias = Float[Array, ""]
ScalarLike: TypeAlias = float | Float[ArrayLike, ""]
Direction: TypeAlias = Float[Array, "*batch 3"]
DirectionLike: TypeAlias = Float[ArrayLike, "*batch 3"]
Values: TypeAlias = Float[Array, "*batch"]
ChannelValues: TypeAlias = Float[Array, "*batch channels"]
