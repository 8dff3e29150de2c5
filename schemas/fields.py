"""Field descriptors that say what a message field may hold on the wire.

A message field is annotated with its Python type; arrays carry an `Array` in `Annotated[...]` that
names the one little-endian dtype, the allowed shapes and whether values must be finite.
"""

from __future__ import annotations

from dataclasses import dataclass

Shape = tuple[int | None, ...]


@dataclass(frozen=True)
class Array:
    """An ndarray field: exact dtype (little-endian str, e.g. "<f4", "|u1"), shapes, finiteness.

    `shapes` lists the allowed shapes; `None` in a shape means any length along that axis.
    """

    dtype: str
    shapes: tuple[Shape, ...]
    finite: bool = True

    def __init__(self, dtype: str, *shapes: Shape, finite: bool = True) -> None:
        object.__setattr__(self, "dtype", dtype)
        object.__setattr__(self, "shapes", shapes)
        object.__setattr__(self, "finite", finite)

    def shape_ok(self, shape: tuple[int, ...]) -> bool:
        return any(
            len(allowed) == len(shape)
            and all(a is None or a == s for a, s in zip(allowed, shape, strict=True))
            for allowed in self.shapes
        )
