"""common.settings: environment and TOML values converted to each field's type; bad ones refused."""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import pytest

from stair_grasp.common.settings import convert, env_values, merged, read_toml


class MyError(Exception):
    """The service's own settings error."""


@dataclass(frozen=True)
class Inner:
    rate: float = 1.0
    pair: tuple[float, float] = (0.0, 1.0)


@dataclass(frozen=True)
class Outer:
    count: int = 1
    name: str = "a"
    on: bool = True
    where: Path | None = None
    names: tuple[str, ...] = ("x",)
    inner: Inner = field(default_factory=Inner)

    def __post_init__(self) -> None:
        if self.count < 0:
            raise MyError("count must be >= 0")


def test_environment_values_are_typed() -> None:
    env = {
        "S_COUNT": "3",
        "S_ON": "No",
        "S_WHERE": "/tmp/x",
        "S_NAMES": " a, b ,,c",
        "S_NAME": "z",
        "OTHER_COUNT": "9",
    }
    values = env_values(Outer, "S_", env, MyError)
    assert values == {"count": 3, "on": False, "where": Path("/tmp/x"), "names": ("a", "b", "c"),
                      "name": "z"}  # fmt: skip


@pytest.mark.parametrize(
    "env",
    [{"S_COUNT": "1.5"}, {"S_COUNT": "many"}, {"S_ON": "maybe"}, {"S_INNER": "1"}],
)
def test_bad_environment_values_are_the_services_error(env: dict[str, str]) -> None:
    with pytest.raises(MyError, match=next(iter(env))):
        env_values(Outer, "S_", env, MyError)


def test_toml_merges_sections_and_refuses_unknown_keys(tmp_path: Path) -> None:
    path = tmp_path / "s.toml"
    path.write_text("count = 2\nnames = ['p', 'q']\n[inner]\nrate = 3\npair = [1, 2]\n")
    got = merged(Outer(), read_toml(path, MyError), str(path), MyError)
    assert got == Outer(count=2, names=("p", "q"), inner=Inner(rate=3.0, pair=(1.0, 2.0)))
    assert isinstance(got.inner.rate, float)
    for table, match in (
        ({"colour": "red"}, "unknown setting 'colour'"),
        ({"inner": {"speed": 1}}, r"\[inner\]: unknown"),
        ({"count": "lots"}, "count='lots'"),
        ({"inner": {"pair": [1, 2, 3]}}, "2 values needed"),
        ({"on": "perhaps"}, "on="),
    ):
        with pytest.raises(MyError, match=match):
            merged(Outer(), table, "s.toml", MyError)
    with pytest.raises(MyError, match="count must be"):  # the class's own check still runs
        merged(Outer(), {"count": -1}, "s.toml", MyError)


def test_unreadable_toml_is_the_services_error(tmp_path: Path) -> None:
    with pytest.raises(MyError, match="cannot read"):
        read_toml(tmp_path / "none.toml", MyError)
    (tmp_path / "bad.toml").write_text("count = = 1\n")
    with pytest.raises(MyError, match="cannot read"):
        read_toml(tmp_path / "bad.toml", MyError)


def test_convert_keeps_typed_toml_values() -> None:
    assert convert(bool, True) is True and convert(int, 4.0) == 4
    assert convert(tuple[int, ...], [1, 2]) == (1, 2)
    with pytest.raises(ValueError):
        convert(int, True)
