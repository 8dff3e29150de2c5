"""The versioned MessagePack codec of conventions.md, with strict validation on decode.

Every message is one MessagePack map with `schema` and `version`; arrays travel as
`{"dtype", "shape", "data"}` with little-endian dtypes only. Decoding checks the schema name and
version, every field's type, every array's dtype, shape, byte length and finiteness, and the
message's own cross-field `_check()`; anything wrong raises `DecodeError`, never something else.
Pickles and object arrays are never produced nor accepted.
"""

from __future__ import annotations

import dataclasses
import math
import types
import typing
from typing import Any, TypeVar, Union, get_args, get_origin

import msgpack
import numpy as np

from stair_grasp.schemas.fields import Array


class SchemaError(Exception):
    """Root of the wire-contract errors."""


class DecodeError(SchemaError):
    """Bytes that are not a valid message of the expected schema and version."""


class EncodeError(SchemaError):
    """A message object that does not satisfy its own schema."""


@dataclasses.dataclass(frozen=True)
class Struct:
    """Base of every nested value type (no schema header of its own)."""

    def _check(self) -> None:
        """Cross-field validation; raise ValueError with a reason."""


@dataclasses.dataclass(frozen=True)
class Message(Struct):
    """Base of every top-level bus message. Subclasses set SCHEMA and VERSION."""

    SCHEMA: typing.ClassVar[str] = ""
    VERSION: typing.ClassVar[int] = 1

    @classmethod
    def encoding(cls) -> str:
        """The Zenoh encoding declared for this message: application/msgpack;schema=NAME/VERSION."""
        return f"application/msgpack;schema={cls.SCHEMA}/{cls.VERSION}"


M = TypeVar("M", bound=Message)
_REGISTRY: dict[str, type[Message]] = {}


def register(cls: type[M]) -> type[M]:
    """Class decorator: make a message decodable by its schema name."""
    if not cls.SCHEMA or cls.SCHEMA in _REGISTRY:
        raise TypeError(f"schema name missing or taken: {cls.SCHEMA!r}")
    _REGISTRY[cls.SCHEMA] = cls
    return cls


def registry() -> dict[str, type[Message]]:
    """All registered message classes by schema name."""
    return dict(_REGISTRY)


_FIELDS: dict[type, tuple[tuple[str, Any, bool], ...]] = {}


def _fields(cls: type) -> tuple[tuple[str, Any, bool], ...]:
    """(name, annotated type, required) for each dataclass field of `cls`, computed once."""
    cached = _FIELDS.get(cls)
    if cached is None:
        hints = typing.get_type_hints(cls, include_extras=True)
        cached = tuple(
            (
                f.name,
                hints[f.name],
                f.default is dataclasses.MISSING and f.default_factory is dataclasses.MISSING,
            )
            for f in dataclasses.fields(cls)
        )
        _FIELDS[cls] = cached
    return cached


def _split_annotated(tp: Any) -> tuple[Any, Array | None]:
    if get_origin(tp) is typing.Annotated:
        base, *extras = get_args(tp)
        spec = next((e for e in extras if isinstance(e, Array)), None)
        return base, spec
    return tp, None


def _optional_inner(tp: Any) -> tuple[Any, bool]:
    origin = get_origin(tp)
    if origin in (Union, types.UnionType):
        args = [a for a in get_args(tp) if a is not type(None)]
        if len(args) == 1 and len(get_args(tp)) == 2:
            return args[0], True
    return tp, False


# ---------------------------------------------------------------------------------------- encode


def _encode_value(value: Any, tp: Any, where: str) -> Any:
    inner, optional = _optional_inner(tp)
    if value is None:
        if optional:
            return None
        raise EncodeError(f"{where}: None where a value is required")
    base, spec = _split_annotated(inner)
    if spec is not None:
        arr = np.asarray(value)
        if arr.dtype.str != spec.dtype:
            arr = arr.astype(np.dtype(spec.dtype))
        _check_array(arr, spec, where, EncodeError)
        return {"dtype": arr.dtype.str, "shape": list(arr.shape), "data": arr.tobytes()}
    origin = get_origin(base)
    if origin is list:
        (item_tp,) = get_args(base)
        return [_encode_value(v, item_tp, f"{where}[{i}]") for i, v in enumerate(value)]
    if origin is dict:
        _, val_tp = get_args(base)
        return {str(k): _encode_value(v, val_tp, f"{where}.{k}") for k, v in value.items()}
    if isinstance(base, type) and issubclass(base, Struct):
        if not isinstance(value, base):
            raise EncodeError(f"{where}: expected {base.__name__}, got {type(value).__name__}")
        return _encode_struct(value)
    return _check_scalar(value, base, where, EncodeError)


def _encode_struct(obj: Struct) -> dict[str, Any]:
    cls = type(obj)
    try:
        obj._check()
    except ValueError as exc:
        raise EncodeError(f"{cls.__name__}: {exc}") from exc
    return {
        name: _encode_value(getattr(obj, name), tp, f"{cls.__name__}.{name}")
        for name, tp, _ in _fields(cls)
    }


def encode(msg: Message) -> bytes:
    """Serialise a message to its MessagePack wire form (checked as strictly as decode checks)."""
    body = _encode_struct(msg)
    body["schema"] = msg.SCHEMA
    body["version"] = msg.VERSION
    return bytes(msgpack.packb(body, use_bin_type=True))


# ---------------------------------------------------------------------------------------- decode


def _check_scalar(value: Any, tp: Any, where: str, err: type[SchemaError]) -> Any:
    if tp is bool:
        if not isinstance(value, bool):
            raise err(f"{where}: expected bool, got {type(value).__name__}")
        return value
    if tp is int:
        if isinstance(value, bool) or not isinstance(value, int | np.integer):
            raise err(f"{where}: expected int, got {type(value).__name__}")
        return int(value)
    if tp is float:
        if isinstance(value, bool) or not isinstance(value, int | float | np.floating | np.integer):
            raise err(f"{where}: expected float, got {type(value).__name__}")
        if not math.isfinite(float(value)):
            raise err(f"{where}: non-finite value {value}")
        return float(value)
    if tp is str:
        if not isinstance(value, str):
            raise err(f"{where}: expected str, got {type(value).__name__}")
        return value
    raise err(f"{where}: unsupported field type {tp!r}")


def _check_array(arr: np.ndarray, spec: Array, where: str, err: type[SchemaError]) -> None:
    if arr.dtype.str != spec.dtype:
        raise err(f"{where}: dtype {arr.dtype.str}, expected {spec.dtype}")
    if not spec.shape_ok(arr.shape):
        raise err(f"{where}: shape {arr.shape} not one of {spec.shapes}")
    if spec.finite and arr.dtype.kind == "f" and not np.isfinite(arr).all():
        raise err(f"{where}: non-finite values")


def _decode_array(raw: Any, spec: Array, where: str) -> np.ndarray:
    if not isinstance(raw, dict) or set(raw) != {"dtype", "shape", "data"}:
        raise DecodeError(f"{where}: not an array map {{dtype, shape, data}}")
    dtype, shape, data = raw["dtype"], raw["shape"], raw["data"]
    if not isinstance(dtype, str) or dtype != spec.dtype:
        raise DecodeError(f"{where}: dtype {dtype!r}, expected {spec.dtype}")
    if not isinstance(shape, list) or not all(
        isinstance(s, int) and not isinstance(s, bool) and s >= 0 for s in shape
    ):
        raise DecodeError(f"{where}: bad shape {shape!r}")
    if not isinstance(data, bytes):
        raise DecodeError(f"{where}: data is not bytes")
    dt = np.dtype(spec.dtype)
    if len(data) != dt.itemsize * math.prod(shape):
        raise DecodeError(f"{where}: {len(data)} bytes for shape {shape} of {dtype}")
    arr = np.frombuffer(data, dtype=dt).reshape(shape)
    _check_array(arr, spec, where, DecodeError)
    return arr


def _decode_value(raw: Any, tp: Any, where: str) -> Any:
    inner, optional = _optional_inner(tp)
    if raw is None:
        if optional:
            return None
        raise DecodeError(f"{where}: null where a value is required")
    base, spec = _split_annotated(inner)
    if spec is not None:
        return _decode_array(raw, spec, where)
    origin = get_origin(base)
    if origin is list:
        if not isinstance(raw, list):
            raise DecodeError(f"{where}: expected a list")
        (item_tp,) = get_args(base)
        return [_decode_value(v, item_tp, f"{where}[{i}]") for i, v in enumerate(raw)]
    if origin is dict:
        if not isinstance(raw, dict) or not all(isinstance(k, str) for k in raw):
            raise DecodeError(f"{where}: expected a map with string keys")
        _, val_tp = get_args(base)
        return {k: _decode_value(v, val_tp, f"{where}.{k}") for k, v in raw.items()}
    if isinstance(base, type) and issubclass(base, Struct):
        return _decode_struct(raw, base, where)
    return _check_scalar(raw, base, where, DecodeError)


S = TypeVar("S", bound=Struct)


def _decode_struct(raw: Any, cls: type[S], where: str) -> S:
    if not isinstance(raw, dict):
        raise DecodeError(f"{where}: expected a map")
    kwargs = {}
    for name, tp, required in _fields(cls):
        if name not in raw:
            if required:
                raise DecodeError(f"{where}: missing field {name!r}")
            continue
        kwargs[name] = _decode_value(raw[name], tp, f"{where}.{name}")
    obj = cls(**kwargs)
    try:
        obj._check()
    except ValueError as exc:
        raise DecodeError(f"{where}: {exc}") from exc
    return obj


def peek_schema(data: bytes) -> str:
    """The schema name a payload claims, for logging; '?' when it has none."""
    try:
        body = msgpack.unpackb(data, raw=False, strict_map_key=True)
    except Exception:
        return "?"
    name = body.get("schema") if isinstance(body, dict) else None
    return name if isinstance(name, str) else "?"


def decode(data: bytes | bytearray | memoryview, expected: type[M] | None = None) -> Message:
    """Parse and validate a payload. With `expected`, the schema must be exactly that class's.

    Raises DecodeError on anything that is not a valid message (never another exception).
    """
    try:
        body = msgpack.unpackb(bytes(data), raw=False, strict_map_key=True, max_bin_len=1 << 30)
    except Exception as exc:  # msgpack raises many types for corrupt input
        raise DecodeError(f"not MessagePack: {exc}") from None
    if not isinstance(body, dict):
        raise DecodeError("payload is not a map")
    name, version = body.pop("schema", None), body.pop("version", None)
    if not isinstance(name, str):
        raise DecodeError("no schema field")
    cls = _REGISTRY.get(name)
    if cls is None:
        raise DecodeError(f"unknown schema {name!r}")
    if expected is not None and cls is not expected:
        raise DecodeError(f"schema {name!r}, expected {expected.SCHEMA!r}")
    if isinstance(version, bool) or version != cls.VERSION:
        raise DecodeError(f"{name}: version {version!r}, this build speaks {cls.VERSION}")
    try:
        return _decode_struct(body, cls, name)
    except DecodeError:
        raise
    except (TypeError, ValueError, OverflowError, MemoryError) as exc:
        raise DecodeError(f"{name}: {exc}") from None


def decode_as(data: bytes | bytearray | memoryview, expected: type[M]) -> M:
    """`decode` typed to the expected message class."""
    msg = decode(data, expected)
    assert isinstance(msg, expected)
    return msg
