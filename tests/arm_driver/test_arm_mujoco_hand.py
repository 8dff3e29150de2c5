"""The driver closes the BarrettHand on an object in the MuJoCo simulator, over real CAN frames:
CLOSE runs until every finger stalls on the object (TSTOP), and the fingers hold it there.

The arm starts with the palm facing down 2 cm above an upright can on the table (the joint angles
found by least squares on Pinocchio FK of the shared robot description).
"""

from __future__ import annotations

import logging
import sys
import time
from collections.abc import Iterator

import numpy as np
import pytest
from arm_world import WorldProcess, sim_profile_settings
from scipy.optimize import least_squares

from stair_grasp.arm_driver.__main__ import SWITCH_INTERVAL
from stair_grasp.arm_driver.control import CommandUpdate
from stair_grasp.arm_driver.driver import ArmDriver
from stair_grasp.arm_driver.hand_control import HandRequest
from stair_grasp.common.robot import params
from stair_grasp.common.robot.model import arm_model, fk_palm
from stair_grasp.simulator import shapes
from stair_grasp.simulator.objects import ObjectSpec
from stair_grasp.simulator.physics import Table
from stair_grasp.simulator.scenes import PlacedObject, Scene

pytestmark = pytest.mark.integration
log = logging.getLogger(__name__)

CAN_RADIUS, CAN_HALF_HEIGHT = 0.035, 0.06
CAN_XY = np.array([0.5, 0.0])
PALM_CLEARANCE = 0.02  # m between the can's top and the palm
FINGERS = ("bh_f1_", "bh_f2_", "bh_f3_")  # link name prefixes of the three fingers


def palm_down_over(point: np.ndarray) -> np.ndarray:
    """Joint angles (7,) that put the palm at `point`, facing straight down (its +z along -z)."""
    model = arm_model()

    def residual(q: np.ndarray) -> np.ndarray:
        pose = fk_palm(model, q)
        return np.concatenate([pose.translation - point, 0.3 * (pose.rotation[:, 2] + [0, 0, 1])])

    fit = least_squares(residual, params.WAM_READY, bounds=(params.WAM_LOWER, params.WAM_UPPER))
    assert np.abs(fit.fun).max() < 1e-6, fit.fun
    return np.asarray(fit.x)


@pytest.fixture
def can_under_the_palm() -> Iterator[tuple[WorldProcess, np.ndarray]]:
    table = Table()
    can = ObjectSpec(
        name="can",
        class_name="can",
        geoms=(shapes.cylinder(CAN_RADIUS, CAN_HALF_HEIGHT),),
        mass=0.3,
        friction=0.8,
        rgba=(0.8, 0.1, 0.1, 1.0),
    )
    centre = np.array([*CAN_XY, table.top_z + CAN_HALF_HEIGHT])
    scene = Scene((PlacedObject(can, tuple(centre), shapes.IDENTITY_QUAT),), table)
    q = palm_down_over(centre + np.array([0.0, 0.0, CAN_HALF_HEIGHT + PALM_CLEARANCE]))
    world = WorldProcess(q, scene)
    try:
        yield world, centre
    finally:
        world.close()


def test_the_hand_closes_on_a_can_and_every_finger_stops_on_it(
    can_under_the_palm: tuple[WorldProcess, np.ndarray],
) -> None:
    world, centre = can_under_the_palm
    before = sys.getswitchinterval()
    sys.setswitchinterval(SWITCH_INTERVAL)
    updates: list[CommandUpdate] = []
    settings = sim_profile_settings(*world.address)
    try:
        with ArmDriver(settings, on_update=updates.append) as driver:
            assert driver.wait_active(5.0) and driver.hand is not None
            driver.hand.submit(HandRequest("close", "close"))
            deadline = time.monotonic() + 20.0
            while time.monotonic() < deadline and not any(
                u.id == "close" and u.state != "executing" for u in updates
            ):
                time.sleep(0.02)
            final = [u for u in updates if u.id == "close"][-1]
            time.sleep(0.1)
            fingers = driver.hand_positions()
            touching = world.ask("contacts", "can")
            state = world.ask("state")
    finally:
        sys.setswitchinterval(before)
    log.info("hand closed on the can: %s rad; touching %s", fingers.round(3), touching)
    assert final.state == "succeeded", final
    for prefix in FINGERS:
        assert any(b.startswith(prefix) for b in touching), (prefix, touching)
    # stopped by the can, short of the closed hand's travel
    assert (fingers[:3] > 0.3).all() and (fingers[:3] < params.PROXIMAL_RANGE[1]).all(), fingers
    position, _ = state["objects"]["can"]
    assert np.linalg.norm(np.array(position[:2]) - centre[:2]) < 0.02  # closed on, not pushed off
