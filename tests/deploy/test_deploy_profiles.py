"""The TOML profiles `up` starts from."""

from __future__ import annotations

import io
import socket
from pathlib import Path

import pytest

from stair_grasp.common.barrett import SOCKETCAND_PORT
from stair_grasp.deploy.launcher import (
    Launcher,
    LaunchError,
    LaunchOptions,
    load_profile,
    module_present,
)


def test_sim_profile_starts_every_service_with_the_api_last() -> None:
    p = load_profile("sim")
    names = [s.name for s in p.services]
    assert names == ["simulator", "perception", "grasp_planner", "arm_driver", "api"]
    assert all(s.module == f"stair_grasp.{s.name}" for s in p.services)
    api = p.services[-1]
    assert api.required and api.wait_alive
    assert p.services[0].wait_alive  # the driver needs the simulator's CAN bus


def test_robot_profile_has_no_simulator_and_drives_can0() -> None:
    p = load_profile("robot")
    names = [s.name for s in p.services]
    assert "simulator" not in names and names[-1] == "api"
    driver = next(s for s in p.services if s.name == "arm_driver")
    assert driver.env == {"STAIR_ARM_CAN_INTERFACE": "socketcan", "STAIR_ARM_CAN_CHANNEL": "can0"}


def test_unknown_or_bad_profiles_are_launch_errors(tmp_path: Path) -> None:
    with pytest.raises(LaunchError, match="known: robot, sim"):
        load_profile("moon")
    bad = tmp_path / "bad.toml"
    bad.write_text("[services.x]\nmodule = 'm'\ncolour = 'red'\n")
    with pytest.raises(LaunchError, match="service x"):
        load_profile(str(bad))
    bad.write_text("[services.x\n")
    with pytest.raises(LaunchError, match=r"bad\.toml"):
        load_profile(str(bad))


def test_module_present() -> None:
    assert module_present("stair_grasp.api")
    assert not module_present("stair_grasp.no_such_service")
    assert not module_present("stair_grasp.common")  # a package with no __main__


def test_a_simulated_instance_gets_a_virtual_can_port_no_other_holds(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    monkeypatch.delenv("STAIR_SIM_CAN_PORT", raising=False)
    monkeypatch.delenv("STAIR_ARM_CAN_PORT", raising=False)
    options = LaunchOptions(load_profile("sim"), tmp_path, bus_port=17000, http_port=18000)
    with socket.socket() as taken:
        try:
            taken.bind(("127.0.0.1", SOCKETCAND_PORT))
            taken.listen()
        except OSError:
            pass  # someone else holds it already: the same situation
        launcher = Launcher(options, io.StringIO())
    assert launcher.can_port is not None and launcher.can_port != SOCKETCAND_PORT
    env = launcher._env()
    assert env["STAIR_SIM_CAN_PORT"] == env["STAIR_ARM_CAN_PORT"] == str(launcher.can_port)
    robot = Launcher(LaunchOptions(load_profile("robot"), tmp_path, 17000, 18000), io.StringIO())
    assert robot.can_port is None and "STAIR_SIM_CAN_PORT" not in robot._env()
