"""The lift tester: a good grasp lifts a block, bad ones do not, collisions fail at once."""

from __future__ import annotations

import numpy as np
import pytest

from stair_grasp.common.robot import model, params
from stair_grasp.simulator import lift, objects, physics, scenes, shapes
from stair_grasp.simulator.errors import CommandError
from stair_grasp.simulator.scenes import PlacedObject, Scene

HALF = (0.03, 0.03, 0.05)


@pytest.fixture(scope="module")
def block_scene() -> Scene:
    blk = objects.ObjectSpec("block", "block", (shapes.box(HALF),), 0.2, 0.6, (0.7, 0.5, 0.3, 1))
    z = physics.TABLE_TOP_Z + HALF[2] + 0.001
    return scenes.settle_scene(Scene((PlacedObject(blk, (0.55, 0.0, z), (0, 0, 0, 1)),)))


@pytest.fixture(scope="module")
def tester(block_scene: Scene) -> lift.LiftTester:
    return lift.LiftTester(block_scene)


def _palm(x: float, y: float, z: float, down: bool = True) -> np.ndarray:
    """A palm pose at (x, y, z): facing down (approach -z of `base`) or up."""
    T = np.eye(4)
    T[:3, :3] = np.diag([-1.0, 1.0, -1.0]) if down else np.eye(3)
    T[:3, 3] = (x, y, z)
    return T


def _top(scene: Scene) -> float:
    return scene.objects[0].position[2] + HALF[2]


def test_a_good_grasp_lifts_the_block(tester: lift.LiftTester, block_scene: Scene) -> None:
    r = tester.trial(_palm(0.55, 0.0, _top(block_scene) + 0.03), spread=0.0, preshape=0.6)
    assert r.success and r.reason == "lifted"
    assert r.object_name == "block" and r.rise > 0.15 and r.contacts > 0
    assert r.extra["clearance"] > 0.1


def test_an_off_centre_grasp_does_not_lift_the_block(
    tester: lift.LiftTester, block_scene: Scene
) -> None:
    """The palm's centre over the block's edge: the fingers brush it or miss it."""
    r = tester.trial(_palm(0.60, 0.0, _top(block_scene) + 0.03), spread=0.0, preshape=0.6)
    assert not r.success and r.reason in ("dropped", "nothing_grasped")
    assert r.rise < 0.05


def test_a_slippery_heavy_block_slips_out_of_the_same_grasp(block_scene: Scene) -> None:
    (p,) = block_scene.objects
    slippery = objects.ObjectSpec("block", "block", p.obj.geoms, 0.5, 0.05, p.obj.rgba)
    scene = Scene((PlacedObject(slippery, p.position, p.quaternion),))
    r = lift.lift_trial(scene, _palm(0.55, 0.0, _top(block_scene) + 0.03), 0.0, 0.6)
    assert not r.success and r.reason == "dropped"


def test_a_hand_in_the_block_is_a_collision(tester: lift.LiftTester, block_scene: Scene) -> None:
    r = tester.trial(_palm(0.55, 0.0, _top(block_scene) - 0.01), spread=0.0, preshape=0.6)
    assert r.reason == "collision_at_pose" and r.penetration > params.COLLISION_TOLERANCE


def test_a_blocked_approach_is_a_collision(tester: lift.LiftTester, block_scene: Scene) -> None:
    """Palm up, 10 cm over the block: clear at the pose, but 5 cm back the palm is in the block."""
    r = tester.trial(_palm(0.55, 0.0, _top(block_scene) + 0.10, down=False), 0.0, 0.0)
    assert r.reason == "collision_at_approach"


def test_trials_are_deterministic_and_the_batch_matches(block_scene: Scene) -> None:
    good = (_palm(0.55, 0.0, _top(block_scene) + 0.03), 0.0, 0.6, 0.0)
    bad = (_palm(0.60, 0.0, _top(block_scene) + 0.03), 0.0, 0.6, 0.0)
    a, b, c = lift.lift_trials(block_scene, [good, bad, good])
    assert (a.success, b.success, c.success) == (True, False, True)
    assert a.rise == c.rise and a.finger_positions == c.finger_positions


def test_out_of_range_hand_settings_are_invalid_grasps(tester: lift.LiftTester) -> None:
    assert tester.trial(_palm(0.55, 0.0, 0.1), spread=4.0, preshape=0.5).reason == "invalid_grasp"
    assert tester.trial(_palm(0.55, 0.0, 0.1), spread=0.0, preshape=3.0).reason == "invalid_grasp"


def test_malformed_poses_are_typed_errors(tester: lift.LiftTester) -> None:
    with pytest.raises(CommandError):
        tester.trial(np.eye(3), 0.0, 0.5)
    bad = np.eye(4)
    bad[0, 0] = 2.0
    with pytest.raises(CommandError):
        tester.trial(bad, 0.0, 0.5)
    with pytest.raises(CommandError):
        tester.trial(np.full((4, 4), np.nan), 0.0, 0.5)


@pytest.mark.integration
def test_a_batch_over_worker_processes_gives_the_same_results(block_scene: Scene) -> None:
    good = (_palm(0.55, 0.0, _top(block_scene) + 0.03), 0.0, 0.6, 0.0)
    bad = (_palm(0.60, 0.0, _top(block_scene) + 0.03), 0.0, 0.6, 0.0)
    grasps = [good, bad, bad, good, good]
    serial = lift.lift_trials(block_scene, grasps)
    parallel = lift.lift_trials(block_scene, grasps, workers=2)
    assert [r.success for r in parallel] == [True, False, False, True, True]
    assert [(r.reason, r.rise) for r in parallel] == [(r.reason, r.rise) for r in serial]


def test_a_pinch_lowering_the_palm_lifts_a_marker_lying_flat() -> None:
    """No palm held still lifts a thin rod off the table: where the closing fingertips reach its
    middle, the open ones press into the table. Moving the palm on while they close does."""
    radius = 0.009
    rod = shapes.segment("capsule", radius, (-0.06, 0.0, 0.0), (0.06, 0.0, 0.0))
    marker = objects.ObjectSpec("marker", "marker", (rod,), 0.025, 0.45, (0.1, 0.2, 0.8, 1))
    placed = PlacedObject(marker, (0.55, 0.0, physics.TABLE_TOP_Z + radius + 0.001), (0, 0, 0, 1))
    scene = scenes.settle_scene(Scene((placed,)))
    preshape = 1.2  # the planner's pinch preshape
    poses, half = model.hand_boxes(0.0, preshape)
    reach = max(
        float(np.abs(half[k]) @ np.abs(poses[k, 2, :3]) + poses[k, 2, 3]) for k in range(1, 7)
    )
    palm = _palm(0.55, 0.0, physics.TABLE_TOP_Z + 0.003 + reach)  # fingertips 3 mm up
    tester = lift.LiftTester(scene)
    held = tester.trial(palm, 0.0, preshape)
    pinch = tester.trial(palm, 0.0, preshape, descent=0.025)
    assert not held.success
    assert pinch.success, pinch
    with pytest.raises(CommandError):
        tester.trial(palm, 0.0, preshape, descent=-0.01)


def test_pose_matrix_reads_a_grasp_pose() -> None:
    T = lift.pose_matrix([0.62, -0.05, 0.11], [0.0, 1.0, 0.0, 0.0])
    assert np.allclose(T[:3, 3], (0.62, -0.05, 0.11))
    assert np.allclose(T[:3, :3], np.diag([-1.0, 1.0, -1.0]))  # palm facing down
