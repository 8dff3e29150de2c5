"""The wire contract: every message round-trips; bad bytes always raise DecodeError, never crash."""

from __future__ import annotations

import dataclasses
import typing

import msgpack
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from stair_grasp import schemas
from stair_grasp.schemas.codec import Struct, _fields, _optional_inner, _split_annotated

FINITE = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, width=32)


def _array(spec: typing.Any) -> st.SearchStrategy[np.ndarray]:
    shape_choice = st.sampled_from(spec.shapes)

    @st.composite
    def build(draw: typing.Any) -> np.ndarray:
        shape = tuple(d if d is not None else draw(st.integers(0, 4)) for d in draw(shape_choice))
        dtype = np.dtype(spec.dtype)
        n = int(np.prod(shape))
        if dtype.kind == "u":
            values = draw(st.lists(st.integers(0, 255), min_size=n, max_size=n))
        else:
            values = draw(st.lists(FINITE, min_size=n, max_size=n))
        return np.array(values, dtype=dtype).reshape(shape)

    return build()


def _value(tp: typing.Any) -> st.SearchStrategy[typing.Any]:
    inner, optional = _optional_inner(tp)
    base, spec = _split_annotated(inner)
    if spec is not None:
        strat = _array(spec)
    elif typing.get_origin(base) is list:
        strat = st.lists(_value(typing.get_args(base)[0]), max_size=2)
    elif typing.get_origin(base) is dict:
        strat = st.dictionaries(st.text(max_size=5), _value(typing.get_args(base)[1]), max_size=3)
    elif isinstance(base, type) and issubclass(base, Struct):
        strat = _struct(base)
    else:
        strat = {
            bool: st.booleans(),
            int: st.integers(-(2**31), 2**31),
            float: st.floats(-1e6, 1e6, allow_nan=False),
            str: st.text(max_size=8),
        }[base]
    return st.one_of(st.none(), strat) if optional else strat


def _unit(n: int) -> st.SearchStrategy[np.ndarray]:
    vec = st.lists(st.floats(-1, 1, allow_nan=False), min_size=n, max_size=n)
    return vec.filter(lambda v: np.linalg.norm(v) > 0.1).map(
        lambda v: np.array(v) / np.linalg.norm(v)
    )


def _transform() -> st.SearchStrategy[np.ndarray]:
    def build(q: np.ndarray, t: list[float]) -> np.ndarray:
        x, y, z, w = q
        T = np.eye(4)
        T[:3, :3] = [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
        T[:3, 3] = t
        return T

    return st.builds(build, _unit(4), st.lists(st.floats(-2, 2), min_size=3, max_size=3))


def _times_and_positions(draw: typing.Any) -> dict[str, np.ndarray]:
    steps = draw(st.lists(st.floats(0.001, 1.0), min_size=1, max_size=4))
    times = np.concatenate([[0.0], np.cumsum(steps)])
    positions = np.array(
        draw(st.lists(st.floats(-3, 3), min_size=7 * len(times), max_size=7 * len(times)))
    ).reshape(len(times), 7)
    return {"times": times, "positions": positions}


def _image_pair(
    draw: typing.Any, names: tuple[str, str], second_float: bool
) -> dict[str, typing.Any]:
    h, w = draw(st.integers(1, 4)), draw(st.integers(1, 4))
    first = np.array(draw(st.lists(st.integers(0, 255), min_size=h * w, max_size=h * w)), np.uint8)
    second = np.array(draw(st.lists(st.floats(0, 5), min_size=h * w, max_size=h * w)), np.float32)
    if not second_float:
        second = second.astype(np.uint8)
    return {names[0]: first.reshape(h, w), names[1]: second.reshape(h, w)}


CHOICES = {
    "mode": schemas.ARM_MODES,
    "action": ("init", "open", "close", "stop"),
    "status": schemas.JOB_STATUSES,
    "stage": schemas.JOB_STAGES,
    "kind": ("single", "clutter", "file"),
    "planner": ("prm", "rrtconnect"),
}
FIELD_STRATEGIES: dict[str, st.SearchStrategy[typing.Any]] = {
    "quaternion": _unit(4),
    "T_base_cam": _transform(),
    "K": st.floats(1, 1000).map(lambda f: np.array([[f, 0, 2], [0, f, 2], [0, 0, 1.0]])),
    "table_plane": st.tuples(_unit(3), st.floats(-1, 1)).map(lambda p: np.append(p[0], p[1])),
    "score": st.floats(0, 1),
    "spread": st.floats(0, 3.14),
    "preshape": st.floats(0, 2.44),
    "descent": st.floats(0, 0.05),
    "json_version": st.sampled_from((1, 2)),
    "rank": st.integers(1, 100),
    "width": st.integers(1, 2000),
    "height": st.integers(1, 2000),
    "top_k": st.integers(1, 100),
    "timeout": st.floats(0.01, 10),
    "baseline": st.floats(0, 1),
    **{name: st.sampled_from(values) for name, values in CHOICES.items()},
}


@st.composite
def _struct_values(draw: typing.Any, cls: type) -> dict[str, typing.Any]:
    values = {name: draw(FIELD_STRATEGIES.get(name, _value(tp))) for name, tp, _ in _fields(cls)}
    if {"times", "positions"} <= values.keys():
        values.update(_times_and_positions(draw))
    if {"left", "right"} <= values.keys():
        values.update(_image_pair(draw, ("left", "right"), second_float=False))
    if {"image", "depth"} <= values.keys() and values["image"] is not None:
        values.update(_image_pair(draw, ("image", "depth"), second_float=True))
    if {"depth", "amplitude"} <= values.keys():
        pair = _image_pair(draw, ("amplitude", "depth"), second_float=True)
        values["depth"] = pair["depth"]
        values["amplitude"] = None if values["amplitude"] is None else pair["depth"] * 2
    if "points" in values:
        n = len(values["points"])
        if values.get("intensity") is not None:
            values["intensity"] = np.ones(n, np.float32)
        if values.get("colour") is not None:
            values["colour"] = np.zeros((n, 3), np.uint8)
    if "state" in values:
        states = schemas.HEALTH_STATES if cls is schemas.Health else schemas.COMMAND_STATES
        values["state"] = draw(st.sampled_from(states))
    if values.get("action") == "move":
        values["spread"] = 0.5
    return values


def _struct(cls: type) -> st.SearchStrategy[typing.Any]:
    return _struct_values(cls).map(lambda values: cls(**values))


def _same(a: typing.Any, b: typing.Any) -> bool:
    if isinstance(a, np.ndarray):
        return isinstance(b, np.ndarray) and a.dtype == b.dtype and np.array_equal(a, b)
    if dataclasses.is_dataclass(a):
        return type(a) is type(b) and all(
            _same(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a)
        )
    if isinstance(a, list):
        return len(a) == len(b) and all(_same(x, y) for x, y in zip(a, b, strict=True))
    if isinstance(a, dict):
        return a.keys() == b.keys() and all(_same(a[k], b[k]) for k in a)
    return bool(a == b)


MESSAGES = sorted(schemas.registry().values(), key=lambda c: c.SCHEMA)


@pytest.mark.parametrize("cls", MESSAGES, ids=lambda c: c.SCHEMA)
@settings(max_examples=25, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(data=st.data())
def test_every_message_round_trips(cls: type, data: st.DataObject) -> None:
    msg = data.draw(_struct(cls))
    wire = schemas.encode(msg)
    back = schemas.decode_as(wire, cls)
    assert _same(msg, back)
    assert schemas.encode(back) == wire


@settings(max_examples=300, deadline=None)
@given(st.binary(max_size=200))
def test_random_bytes_raise_decode_error_only(blob: bytes) -> None:
    with pytest.raises(schemas.DecodeError):
        schemas.decode(blob)


def _valid_cloud_bytes() -> bytes:
    pts = np.arange(12, dtype=np.float32).reshape(4, 3)
    return schemas.encode(
        schemas.PointCloud(stamp=1.0, seq=1, sensor="tof", frame_id="base", points=pts)
    )


@settings(max_examples=300, deadline=None)
@given(st.data())
def test_mutated_bytes_decode_or_raise_decode_error(data: st.DataObject) -> None:
    wire = bytearray(_valid_cloud_bytes())
    for _ in range(data.draw(st.integers(1, 4))):
        i = data.draw(st.integers(0, len(wire) - 1))
        wire[i] = data.draw(st.integers(0, 255))
    cut = data.draw(st.integers(0, len(wire)))
    try:
        msg = schemas.decode(bytes(wire[:cut]))
    except schemas.DecodeError:
        return
    assert isinstance(msg, schemas.Message)


def _body(**changes: typing.Any) -> bytes:
    body = msgpack.unpackb(_valid_cloud_bytes())
    body.update(changes)
    return msgpack.packb(body, use_bin_type=True)


@pytest.mark.parametrize(
    ("changes", "reason"),
    [
        ({"schema": "stair.Nope"}, "unknown schema"),
        ({"version": 2}, "version"),
        ({"version": True}, "version"),
        ({"seq": "one"}, "expected int"),
        ({"stamp": float("nan")}, "non-finite"),
        ({"points": {"dtype": ">f4", "shape": [4, 3], "data": b"\0" * 48}}, "dtype"),
        ({"points": {"dtype": "<f4", "shape": [4, 2], "data": b"\0" * 32}}, "shape"),
        ({"points": {"dtype": "<f4", "shape": [4, 3], "data": b"\0" * 40}}, "bytes"),
        ({"points": {"dtype": "|O", "shape": [1, 3], "data": b"\0" * 24}}, "dtype"),
        (
            {
                "points": {
                    "dtype": "<f4",
                    "shape": [1, 3],
                    "data": np.full(3, np.nan, "<f4").tobytes(),
                }
            },
            "non-finite",
        ),
        ({"intensity": {"dtype": "<f4", "shape": [2], "data": b"\0" * 8}}, "rows"),
    ],
)
def test_bad_fields_name_the_reason(changes: dict[str, typing.Any], reason: str) -> None:
    with pytest.raises(schemas.DecodeError, match=reason):
        schemas.decode(_body(**changes))


def test_missing_required_field() -> None:
    body = msgpack.unpackb(_valid_cloud_bytes())
    del body["points"]
    with pytest.raises(schemas.DecodeError, match="missing field 'points'"):
        schemas.decode(msgpack.packb(body, use_bin_type=True))


def test_expected_type_is_enforced() -> None:
    with pytest.raises(schemas.DecodeError, match=r"expected 'stair\.Scene'"):
        schemas.decode_as(_valid_cloud_bytes(), schemas.Scene)


def test_encoding_string_and_grasp_json() -> None:
    assert schemas.PointCloud.encoding() == "application/msgpack;schema=stair.PointCloud/1"
    grasp = schemas.Grasp(
        rank=1,
        score=0.93,
        palm_pose=schemas.Pose(
            position=np.array([0.62, -0.05, 0.11]), quaternion=np.array([0, 1.0, 0, 0])
        ),
        spread=0.0,
        preshape=0.6,
    )
    out = schemas.GraspList(request_id="r", stamp=0.0, grasps=[grasp]).to_json()
    assert out == {
        "frame_id": "base",
        "grasps": [
            {
                "rank": 1,
                "score": 0.93,
                "palm_pose": {"position": [0.62, -0.05, 0.11], "quaternion": [0.0, 1.0, 0.0, 0.0]},
                "spread": 0.0,
                "preshape": 0.6,
                "joints": None,
                "features": {},
            }
        ],
    }


def test_grasp_json_version_2_says_so_and_carries_each_grasp_s_descent() -> None:
    pose = schemas.Pose(position=np.array([0.6, 0.0, 0.02]), quaternion=np.array([0, 1.0, 0, 0]))
    pinch = schemas.Grasp(rank=1, score=0.8, palm_pose=pose, spread=0.0, preshape=1.4,
                          descent=0.025)  # fmt: skip
    held = schemas.Grasp(rank=2, score=0.7, palm_pose=pose, spread=0.0, preshape=0.6)
    out = schemas.GraspList(request_id="r", stamp=0.0, grasps=[pinch, held], json_version=2)
    doc = out.to_json()
    assert doc["version"] == 2
    assert [g["descent"] for g in doc["grasps"]] == [0.025, 0.0]
    far = schemas.Grasp(rank=1, score=0.5, palm_pose=pose, spread=0.0, preshape=1.4, descent=0.2)
    with pytest.raises(schemas.EncodeError, match="descent"):
        schemas.encode(schemas.GraspList(request_id="r", stamp=0.0, grasps=[far]))


def test_encode_refuses_invalid_messages() -> None:
    with pytest.raises(schemas.EncodeError, match="quaternion"):
        schemas.encode(
            schemas.MotionRequest(
                request_id="r",
                start=np.zeros(7),
                grasps=[
                    schemas.Grasp(
                        rank=1,
                        score=0.5,
                        palm_pose=schemas.Pose(position=np.zeros(3), quaternion=np.zeros(4)),
                        spread=0.0,
                        preshape=0.0,
                    )
                ],
            )
        )


def test_keys_layout() -> None:
    assert schemas.keys.key("wam1", schemas.keys.ARM_STATE) == "stair/wam1/arm/state"
    assert schemas.keys.alive("wam1", "api") == "stair/wam1/alive/api"
    for bad in ("/arm/state", "Arm/State", "arm//state"):
        with pytest.raises(ValueError):
            schemas.keys.key("wam1", bad)
