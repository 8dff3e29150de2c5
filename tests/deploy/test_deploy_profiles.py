"""The TOML profiles `up` starts from."""

from __future__ import annotations

from pathlib import Path

import pytest

from stair_grasp.deploy.launcher import LaunchError, load_profile, module_present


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
