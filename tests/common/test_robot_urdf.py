"""The generated URDF: loads in Pinocchio and MuJoCo, follows the DH table and the palm frame."""

from __future__ import annotations

import coal
import mujoco
import numpy as np
import pinocchio as pin
import pytest

from stair_grasp.common.robot import model, params, urdf

HAND_JOINTS = [
    "bh_f1_spread",
    "bh_f1_prox",
    "bh_f1_dist",
    "bh_f2_spread",
    "bh_f2_prox",
    "bh_f2_dist",
    "bh_f3_prox",
    "bh_f3_dist",
]


def dh_flange(q: np.ndarray) -> np.ndarray:
    """The flange pose from the DH table, written out independently of the URDF."""
    T = np.eye(4)
    for theta, row in zip(q, params.WAM_DH, strict=True):
        ct, st = np.cos(theta), np.sin(theta)
        ca, sa = np.cos(row.alpha), np.sin(row.alpha)
        T = T @ np.array(
            [
                [ct, -st * ca, st * sa, row.a * ct],
                [st, ct * ca, -ct * sa, row.a * st],
                [0.0, sa, ca, row.d],
                [0.0, 0.0, 0.0, 1.0],
            ]
        )
    return T


@pytest.fixture(scope="module")
def arm():
    model = pin.buildModelFromXML(urdf.wam_urdf(with_hand=True))
    return model, model.createData()


@pytest.fixture(scope="module")
def hand():
    model = pin.buildModelFromXML(urdf.hand_urdf())
    return model, model.createData()


@pytest.mark.parametrize("text", [urdf.wam_urdf(True), urdf.wam_urdf(False), urdf.hand_urdf()])
def test_loads_in_pinocchio_and_mujoco(text: str) -> None:
    model = pin.buildModelFromXML(text)
    geom = pin.buildGeomFromUrdfString(model, text, pin.GeometryType.COLLISION)
    mj = mujoco.MjModel.from_xml_string(text)
    assert mj.nq == model.nq
    assert mj.ngeom == len(geom.geometryObjects) > 0
    names = {mj.body(i).name for i in range(mj.nbody)}
    bodies = {f.name for f in model.frames if f.type == pin.BODY}
    assert bodies <= names


def test_mujoco_reads_the_same_kinematics(arm) -> None:
    model_, data = arm
    mj = mujoco.MjModel.from_xml_string(urdf.wam_urdf())
    mj_data = mujoco.MjData(mj)
    assert [mj.joint(i).name for i in range(mj.njnt)] == list(model_.names)[1:]
    rng = np.random.default_rng(6)
    for _ in range(5):
        q = rng.uniform(model_.lowerPositionLimit, model_.upperPositionLimit)
        mj_data.qpos[:] = q
        mujoco.mj_kinematics(mj, mj_data)
        pin.framesForwardKinematics(model_, data, q)
        for body in ("wam_link4", "bh_palm", "bh_f1_dist_link", "bh_f3_prox_link"):
            pose = data.oMf[model_.getFrameId(body)]
            np.testing.assert_allclose(mj_data.body(body).xpos, pose.translation, atol=1e-12)
            np.testing.assert_allclose(
                mj_data.body(body).xmat.reshape(3, 3), pose.rotation, atol=1e-12
            )


def test_joint_names_limits_and_mimics(arm) -> None:
    model, _ = arm
    assert list(model.names)[1:] == [*urdf.ARM_JOINTS, *HAND_JOINTS]
    np.testing.assert_allclose(model.lowerPositionLimit[:7], params.WAM_LOWER)
    np.testing.assert_allclose(model.upperPositionLimit[:7], params.WAM_UPPER)
    np.testing.assert_allclose(model.effortLimit[:7], params.WAM_TORQUE_LIMITS)
    np.testing.assert_allclose(
        model.upperPositionLimit[7:10], [np.pi, params.PROXIMAL_RANGE[1], params.DISTAL_RANGE[1]]
    )
    mj = mujoco.MjModel.from_xml_string(urdf.wam_urdf())
    assert mj.neq == 4  # F2 spread follows F1; three distal couplings
    coupling = sorted(round(float(mj.eq_data[i, 1]), 6) for i in range(mj.neq))
    assert coupling == sorted([1.0] + [round(params.DISTAL_COUPLING, 6)] * 3)


def test_flange_follows_the_dh_table(arm) -> None:
    model, data = arm
    rng = np.random.default_rng(1)
    flange, palm = model.getFrameId("wam_flange"), model.getFrameId("bh_palm")
    for _ in range(20):
        q = np.zeros(model.nq)
        q[:7] = rng.uniform(params.WAM_LOWER, params.WAM_UPPER)
        pin.framesForwardKinematics(model, data, q)
        T = dh_flange(q[:7])
        np.testing.assert_allclose(data.oMf[flange].homogeneous, T, atol=1e-12)
        flange_to_palm = np.eye(4)
        flange_to_palm[2, 3] = params.FLANGE_TO_PALM
        expected_palm = T @ flange_to_palm
        np.testing.assert_allclose(data.oMf[palm].homogeneous, expected_palm, atol=1e-12)


def test_base_link_sits_below_the_shoulder(arm) -> None:
    model, data = arm
    pin.framesForwardKinematics(model, data, np.zeros(model.nq))
    np.testing.assert_allclose(
        data.oMf[model.getFrameId("base_link")].translation, [0, 0, -params.WAM_BASE_HEIGHT]
    )


@pytest.mark.parametrize("spread", [0.0, 0.7, np.pi / 2, np.pi])
def test_knuckles_follow_the_spread(hand, spread: float) -> None:
    model, data = hand
    q = np.zeros(model.nq)
    q[0] = q[3] = spread
    pin.framesForwardKinematics(model, data, q)
    got = [data.oMf[model.getFrameId(f"bh_f{f}_prox_link")].translation for f in (1, 2, 3)]
    np.testing.assert_allclose(got, params.knuckle_positions(spread), atol=1e-12)
    # Flat fingers point outward along finger_directions.
    for f, direction in zip((1, 2, 3), params.finger_directions(spread), strict=True):
        R = data.oMf[model.getFrameId(f"bh_f{f}_prox_link")].rotation
        np.testing.assert_allclose(R[:, 0], direction, atol=1e-12)


def test_proximal_at_90_degrees_stands_along_z_and_distal_bends_inward(hand) -> None:
    model, data = hand
    q = np.zeros(model.nq)
    q[[1, 4, 6]] = np.pi / 2
    pin.framesForwardKinematics(model, data, q)
    knuckles = params.knuckle_positions(0.0)
    for i, f in enumerate((1, 2, 3)):
        dist = data.oMf[model.getFrameId(f"bh_f{f}_dist_link")]
        np.testing.assert_allclose(
            dist.translation, knuckles[i] + [0, 0, params.PROXIMAL_LENGTH], atol=1e-12
        )
        # The distal link leans 42 deg toward the palm centre (-direction).
        outward = params.finger_directions(0.0)[i]
        x = dist.rotation[:, 0]
        assert np.isclose(x @ outward, -np.sin(params.DISTAL_BEND))
        assert np.isclose(x[2], np.cos(params.DISTAL_BEND))


def test_hand_collision_boxes_are_the_conventions(hand) -> None:
    model, _ = hand
    text = urdf.hand_urdf()
    geom = pin.buildGeomFromUrdfString(model, text, pin.GeometryType.COLLISION)
    sizes = sorted(tuple(np.round(2 * o.geometry.halfSide, 6)) for o in geom.geometryObjects)
    assert sizes.count((0.05, 0.022, 0.016)) == 3
    assert sizes.count((0.07, 0.025, 0.018)) == 3
    assert (0.09, 0.124, 0.084) in sizes
    palm = next(o for o in geom.geometryObjects if o.name.startswith("bh_palm"))
    np.testing.assert_allclose(palm.placement.translation, [0, 0, params.PALM_Z_MIN / 2])


def test_hand_in_the_arm_urdf_is_the_same_hand(arm, hand) -> None:
    model, data = arm
    hmodel, hdata = hand
    rng = np.random.default_rng(2)
    q = np.zeros(model.nq)
    q[:7] = rng.uniform(params.WAM_LOWER, params.WAM_UPPER)
    q[7:] = rng.uniform(model.lowerPositionLimit[7:], model.upperPositionLimit[7:])
    pin.framesForwardKinematics(model, data, q)
    pin.framesForwardKinematics(hmodel, hdata, q[7:])
    palm = data.oMf[model.getFrameId("bh_palm")]
    for f in (1, 2, 3):
        name = f"bh_f{f}_dist_link"
        np.testing.assert_allclose(
            (palm.inverse() * data.oMf[model.getFrameId(name)]).homogeneous,
            hdata.oMf[hmodel.getFrameId(name)].homogeneous,
            atol=1e-12,
        )


def test_masses(arm) -> None:
    model, _ = arm
    hand_mass = mujoco.MjModel.from_xml_string(urdf.hand_urdf()).body_mass.sum()
    assert hand_mass == pytest.approx(params.HAND_MASS, abs=0.06)
    assert pin.computeTotalMass(model) == pytest.approx(params.WAM_LINK_MASSES.sum() + hand_mass)
    for inertia in model.inertias[1:]:
        assert np.all(np.linalg.eigvalsh(inertia.inertia) > 0)


# --- the Pinocchio loaders (common/robot/model.py) ---------------------------------------------


def test_arm_model_locks_the_hand_at_its_preshape() -> None:
    open_model = model.arm_model()
    curled = model.arm_model(spread=0.5, preshape=1.2)
    assert open_model.nq == curled.nq == 7
    assert model.arm_model() is open_model  # cached
    q = np.random.default_rng(3).uniform(params.WAM_LOWER, params.WAM_UPPER)
    np.testing.assert_allclose(
        model.fk_palm(open_model, q).homogeneous, model.fk_palm(curled, q).homogeneous
    )
    full = pin.buildModelFromXML(urdf.wam_urdf())
    data = full.createData()
    pin.framesForwardKinematics(full, data, np.concatenate([q, model.hand_configuration(0.5, 1.2)]))
    tip = full.getFrameId("bh_f1_dist_link")
    reduced_data = curled.createData()
    pin.framesForwardKinematics(curled, reduced_data, q)
    np.testing.assert_allclose(
        reduced_data.oMf[curled.getFrameId("bh_f1_dist_link")].homogeneous,
        data.oMf[tip].homogeneous,
        atol=1e-12,
    )


def test_hand_configuration() -> None:
    q = model.hand_configuration(0.3, 1.4)
    np.testing.assert_allclose(q[[0, 3]], 0.3)
    np.testing.assert_allclose(q[[1, 4, 6]], 1.4)
    np.testing.assert_allclose(q[[2, 5, 7]], 1.4 * params.DISTAL_COUPLING)
    assert list(model.hand_model().names)[1:] == list(model.HAND_JOINTS)
    with pytest.raises(ValueError):
        model.hand_configuration(-0.1, 0.0)
    with pytest.raises(ValueError):
        model.hand_configuration(0.0, 3.0)


def test_self_collision_pairs_are_free_at_home_and_ready() -> None:
    arm = model.arm_model()
    geom = model.arm_collision_model()
    assert len(geom.collisionPairs) > 50
    geom_data = pin.GeometryData(geom)
    data = arm.createData()
    home = np.clip(params.WAM_HOME, params.WAM_LOWER, params.WAM_UPPER)
    for q in (home, params.WAM_READY, np.zeros(7)):
        assert not pin.computeCollisions(arm, data, geom, geom_data, q, False)
    # Folding the hand back onto the upper arm does collide.
    folded = np.array([0.0, 0.0, 0.0, 3.1, 0.0, 1.6, 0.0])
    assert pin.computeCollisions(arm, data, geom, geom_data, folded, False)
    # A copy per call: adding the scene to one leaves the cached model alone.
    geom.addGeometryObject(pin.GeometryObject("table", 0, pin.SE3.Identity(), coal.Box(1, 1, 1)))
    assert model.arm_collision_model().ngeoms == geom.ngeoms - 1


def test_bodies_two_joints_apart_never_touch_within_limits() -> None:
    arm = model.arm_model()
    geom = model.arm_collision_model()
    objects = geom.geometryObjects
    near = [
        k
        for k, pair in enumerate(geom.collisionPairs)
        if abs(int(objects[pair.first].parentJoint) - int(objects[pair.second].parentJoint)) == 2
    ]
    assert len(near) >= 10
    geom_data = pin.GeometryData(geom)
    data = arm.createData()
    rng = np.random.default_rng(7)
    corners = np.array(np.meshgrid(*zip(params.WAM_LOWER, params.WAM_UPPER, strict=True)))
    samples = np.vstack(
        [rng.uniform(params.WAM_LOWER, params.WAM_UPPER, (300, 7)), corners.reshape(7, -1).T]
    )
    for q in samples:
        pin.computeCollisions(arm, data, geom, geom_data, q, False)
        assert not any(geom_data.collisionResults[k].isCollision() for k in near), q


def test_gravity_torques_are_the_gradient_of_potential_energy() -> None:
    arm = model.arm_model()
    data = arm.createData()
    rng = np.random.default_rng(4)
    for _ in range(5):
        q = rng.uniform(params.WAM_LOWER, params.WAM_UPPER)
        eps = 1e-6
        grad = np.array(
            [
                (
                    pin.computePotentialEnergy(arm, data, q + eps * e)
                    - pin.computePotentialEnergy(arm, data, q - eps * e)
                )
                / (2 * eps)
                for e in np.eye(7)
            ]
        )
        tau = model.gravity_torques(q)
        np.testing.assert_allclose(tau, grad, atol=1e-5)
        assert tau[0] == pytest.approx(0.0, abs=1e-9)  # J1 is vertical
    # The hand's weight is in it: with the arm horizontal, J2 holds arm and hand.
    horizontal = np.array([0.0, np.pi / 2, 0.0, 0.0, 0.0, 0.0, 0.0])
    bare = pin.buildModelFromXML(urdf.wam_urdf(with_hand=False))
    bare_tau = pin.rnea(bare, bare.createData(), horizontal, np.zeros(7), np.zeros(7))
    lever = np.linalg.norm(model.fk_palm(arm, horizontal).translation[:2])
    extra = abs(model.gravity_torques(horizontal)[1]) - abs(bare_tau[1])
    assert extra == pytest.approx(params.HAND_MASS * 9.81 * lever, rel=0.15)


def _torques_holding(q7: np.ndarray, hand_q: np.ndarray, mass: float, depth: float) -> np.ndarray:
    """The torques that hold the arm, the hand at `hand_q` (8,) and `mass` kg `depth` m in front
    of the palm still: the payload added to the palm's body, the model's gravity computed anew."""
    full = pin.buildModelFromXML(urdf.wam_urdf(with_hand=True))
    palm = full.frames[full.getFrameId(model.PALM_FRAME)]
    at = palm.placement.act(np.array([0.0, 0.0, depth]))  # in the palm joint's frame
    full.inertias[palm.parentJoint] += pin.Inertia(mass, at, np.zeros((3, 3)))
    q = np.concatenate([q7, hand_q])
    zero = np.zeros(full.nv)
    return np.asarray(pin.rnea(full, full.createData(), q, zero, zero))[:7]


def _hand_q(spread: float, links: np.ndarray) -> np.ndarray:
    """The hand's configuration (8,) with F1, F2, F3 at links (2, 3): proximal, distal angles."""
    q = model.hand_configuration(spread, 0.0)
    q[[1, 4, 6]] = links[0]
    q[[2, 5, 7]] = links[1]
    return q


@pytest.mark.parametrize("mass", [0.0, 0.02, 0.4])
def test_held_mass_is_the_payload_the_torques_carry(mass: float) -> None:
    rng = np.random.default_rng(5)
    for fingers in ([1.2, 1.4, 0.9], [0.0, 0.0, 0.0]):
        q7 = rng.uniform(params.WAM_LOWER, params.WAM_UPPER)
        hand = np.array([*fingers, 0.3])  # [F1, F2, F3, spread]
        coupled = np.stack([fingers, params.DISTAL_COUPLING * np.array(fingers)])
        tau = _torques_holding(q7, _hand_q(0.3, coupled), mass, 0.05)
        np.testing.assert_allclose(model.holding_torques(q7, hand, mass, 0.05), tau, atol=1e-9)
        # the links as they stand explain the torques best, whatever else they might be doing
        assert model.held_mass(q7, hand, tau, 0.05) == pytest.approx(mass, abs=1e-6)


def test_finger_links_account_for_the_motor_travel() -> None:
    motor = np.array([0.3, 1.5, 3.2])
    coupled = model.finger_links(motor)
    np.testing.assert_allclose(coupled[0], [0.3, 1.5, params.PROXIMAL_RANGE[1]])
    np.testing.assert_allclose(coupled[1][:2], params.DISTAL_COUPLING * motor[:2])
    assert coupled[1][2] == pytest.approx(params.DISTAL_RANGE[1])
    early = model.finger_links(motor, np.array([True, True, True]))
    # broken away: the reading is the proximal angle plus the distal travel past the coupling
    travel = early[0] + early[1] - params.DISTAL_COUPLING * early[0]
    np.testing.assert_allclose(travel[:2], motor[:2])
    assert early[1][1] == pytest.approx(params.DISTAL_RANGE[1])  # as early as 1.5 rad allows
    assert early[0][1] < coupled[0][1]
    np.testing.assert_allclose(early[:, 2], coupled[:, 2])  # fully closed: no choice


def test_a_broken_away_finger_does_not_weigh_like_a_load() -> None:
    """A finger stalled on the table reads the proximal angle plus its distal link's travel: the
    links taken as coupled put the hand's own weight elsewhere, which looked like grams held."""
    rng = np.random.default_rng(11)
    motor = np.array([1.45, 1.45, 1.45])
    hand = np.array([*motor, 0.0])
    broken = model.finger_links(motor, np.array([True, True, True]))
    ghosts = []
    for _ in range(6):
        q7 = rng.uniform(params.WAM_LOWER, params.WAM_UPPER)
        tau = _torques_holding(q7, _hand_q(0.0, broken), 0.0, 0.05)
        weighed = model.held_mass(q7, hand, tau, 0.05)
        if np.isnan(weighed):
            continue
        assert weighed == pytest.approx(0.0, abs=1e-6)
        own = model.holding_torques(q7, hand)
        per_kg = model.holding_torques(q7, hand, 1.0, 0.05) - own
        ghosts.append(per_kg @ (tau - own) / (per_kg @ per_kg))  # the links taken as coupled
    assert max(np.abs(ghosts)) > 0.005  # what the coupled model alone reads: 5 g and more


@pytest.mark.parametrize("broken", [(True, False, False), (False, True, True)])
def test_a_light_load_is_weighed_whichever_way_the_links_stand(broken: tuple[bool, ...]) -> None:
    """A 20 g marker pinched by fingers some of which broke away weighs 20 g: the least load any
    way of the links explains reads less (9-20 g here), which the executive took for an empty
    hand."""
    rng = np.random.default_rng(3)
    motor = np.array([1.95, 1.95, 1.8])
    hand = np.array([*motor, 0.0])
    links = model.finger_links(motor, np.array(broken))
    weighed = []
    for _ in range(8):
        q7 = rng.uniform(params.WAM_LOWER, params.WAM_UPPER)
        tau = _torques_holding(q7, _hand_q(0.0, links), 0.02, 0.05)
        weighed.append(model.held_mass(q7, hand, tau, 0.05))
    weighed = [w for w in weighed if not np.isnan(w)]
    assert len(weighed) >= 4
    np.testing.assert_allclose(weighed, 0.02, atol=1e-6)


def test_a_pose_that_cannot_weigh_gives_nan() -> None:
    up = np.zeros(7)  # the palm straight above the shoulder: a weight there loads no joint
    hand = np.zeros(4)
    assert np.isnan(model.held_mass(up, hand, model.holding_torques(up, hand, 0.5, 0.05), 0.05))


def test_bad_joint_vectors_are_refused() -> None:
    with pytest.raises(ValueError):
        model.gravity_torques(np.zeros(6))
    with pytest.raises(ValueError):
        model.fk_palm(model.arm_model(), np.full(7, np.nan))
