"""Array field types shared by the messages (annotated numpy arrays)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Annotated, Any, TypeVar, dataclass_transform

import numpy as np
import numpy.typing as npt

from stair_grasp.schemas.fields import Array

F64 = npt.NDArray[np.float64]
F32 = npt.NDArray[np.float32]
U8 = npt.NDArray[np.uint8]

Vec3 = Annotated[F64, Array("<f8", (3,))]
Quat = Annotated[F64, Array("<f8", (4,))]
Joints = Annotated[F64, Array("<f8", (7,))]
Mat3 = Annotated[F64, Array("<f8", (3, 3))]
Mat4 = Annotated[F64, Array("<f8", (4, 4))]
Points = Annotated[F32, Array("<f4", (None, 3))]
Viewpoints = Annotated[F64, Array("<f8", (None, 3))]
Image8 = Annotated[U8, Array("|u1", (None, None), (None, None, 3))]
Depth = Annotated[F32, Array("<f4", (None, None))]

T = TypeVar("T")


@dataclass_transform(frozen_default=True, kw_only_default=True, eq_default=False)
def struct(cls: type[T]) -> type[T]:
    """The dataclass form of every message and struct: frozen, keyword-only, no array __eq__."""
    return dataclass(frozen=True, eq=False, kw_only=True)(cls)


def empty(dtype: str, *shape: int) -> Any:
    """A default-factory for an empty array field."""
    return lambda: np.zeros(shape, dtype=np.dtype(dtype))
