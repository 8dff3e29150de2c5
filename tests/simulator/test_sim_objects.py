"""Objects: every class builds reproducibly and settles; concave parts hold things; user meshes."""

from __future__ import annotations

from dataclasses import replace

import mujoco
import numpy as np
import pytest
import trimesh
from scipy.spatial.transform import Rotation

from stair_grasp.simulator import objects, physics, scenes, shapes
from stair_grasp.simulator.errors import ObjectError
from stair_grasp.simulator.scenes import PlacedObject, Scene


def test_class_lists_are_named_and_cover_the_paper() -> None:
    assert objects.TRAIN_CLASSES == ("plate", "bowl", "block")
    assert len(objects.NOVEL_CLASSES) >= 10
    assert not set(objects.TRAIN_CLASSES) & set(objects.NOVEL_CLASSES)
    assert not set(objects.PROCEDURAL_CLASSES) & set(objects.NOVEL_CLASSES)


@pytest.mark.parametrize("cls", objects.ALL_CLASSES)
def test_every_class_builds_reproducibly_and_settles(cls: str) -> None:
    a = objects.make_object(cls, np.random.default_rng(7))
    b = objects.make_object(cls, np.random.default_rng(7))
    assert a == b
    assert a.class_name == cls and a.geoms
    assert objects.MASS_RANGE[0] <= a.mass <= objects.MASS_RANGE[1]
    assert np.isclose(a.geom_masses().sum(), a.mass)
    (p,) = scenes.single_object_scene(seed=5, classes=(cls,)).objects
    assert p.obj.class_name == cls
    lowest = p.obj.bounds(Rotation.from_quat(p.quaternion).as_matrix())[0, 2] + p.position[2]
    assert lowest == pytest.approx(physics.TABLE_TOP_Z, abs=0.01)
    assert scenes.WORKSPACE_X[0] - 0.05 < p.position[0] < scenes.WORKSPACE_X[1] + 0.05


def test_random_draws_differ_between_seeds() -> None:
    a = objects.make_object("bowl", np.random.default_rng(1))
    b = objects.make_object("bowl", np.random.default_rng(2))
    assert a != b


def _assert_one_body(obj: objects.ObjectSpec) -> None:
    """Every part of obj touches another: MuJoCo finds contacts between the parts placed as free
    bodies, and they link up into one."""
    if len(obj.geoms) == 1:
        return
    parts = tuple(
        PlacedObject(replace(obj, name=f"p{i}", geoms=(g,)), (0, 0, 1), (0, 0, 0, 1))
        for i, g in enumerate(obj.geoms)
    )
    model = physics.compile_spec(scenes.build_spec(Scene(parts)))
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    touching = {
        frozenset((model.geom_bodyid[c.geom1], model.geom_bodyid[c.geom2]))
        for c in data.contact[: data.ncon]
    }
    linked = {model.body(parts[0].body_name).id}
    for _ in parts:
        linked |= {b for pair in touching if pair & linked for b in pair}
    assert len(linked) == len(parts), obj


def test_procedural_objects_are_one_body_of_varied_primitives() -> None:
    """The parts of a procedural object make one body, the union is centred, and the draws mix
    kinds and part counts."""
    rng = np.random.default_rng(11)
    drawn = [objects.make_object("procedural", rng) for _ in range(40)]
    assert {len(o.geoms) for o in drawn} == {1, 2, 3, 4}
    assert {g.kind for o in drawn for g in o.geoms} == set(shapes.GEOM_KINDS)
    for obj in drawn:
        b = obj.bounds()
        assert np.allclose(b.mean(axis=0), 0.0, atol=1e-9)
        assert np.all(b[1] - b[0] < 0.3)
        _assert_one_body(obj)


def test_columns_are_one_body_and_most_stand_taller_than_wide() -> None:
    """A column's pieces make one body on a flat base; settled on the table, most of them stand
    (taller than wide), which the low training classes never do."""
    rng = np.random.default_rng(5)
    drawn = [objects.make_object("column", rng) for _ in range(20)]
    assert {len(o.geoms) for o in drawn} == {1, 2, 3}
    for obj in drawn:
        assert obj.geoms[0].kind in ("box", "cylinder")
        _assert_one_body(obj)
    standing = 0
    for seed in range(8):
        (p,) = scenes.single_object_scene(seed=seed, classes=("column",)).objects
        b = p.obj.bounds(Rotation.from_quat(p.quaternion).as_matrix())
        height, width = b[1, 2] - b[0, 2], max(b[1, :2] - b[0, :2])
        standing += height > width
    assert standing >= 6


def test_slender_objects_are_one_long_low_body() -> None:
    """A slender object's pieces make one body, at least three times as long as it is tall, and
    settled on the table it still lies flat."""
    rng = np.random.default_rng(3)
    drawn = [objects.make_object("slender", rng) for _ in range(20)]
    assert {len(o.geoms) for o in drawn} == {1, 2, 3}
    assert {g.kind for o in drawn for g in o.geoms} == {"capsule", "cylinder", "box"}
    for obj in drawn:
        size = np.diff(obj.bounds(), axis=0)[0]
        assert max(size[:2]) >= 3 * size[2], obj
        _assert_one_body(obj)
    for seed in range(4):
        (p,) = scenes.single_object_scene(seed=seed, classes=("slender",)).objects
        b = p.obj.bounds(Rotation.from_quat(p.quaternion).as_matrix())
        assert b[1, 2] - b[0, 2] < 0.045


def test_unknown_class_is_a_typed_error() -> None:
    with pytest.raises(ObjectError, match="unknown object class"):
        objects.make_object("teapot", np.random.default_rng(0))


def test_a_bowl_made_of_tiles_holds_a_ball() -> None:
    """The concave wall is real: a ball dropped into a bowl stays inside it."""
    bowl = objects.make_object("bowl", np.random.default_rng(3), name="bowl")
    ball = objects.ObjectSpec("ball", "ball", (shapes.sphere(0.02),), 0.05, 0.5, (1, 0, 0, 1))
    z_bowl = physics.TABLE_TOP_Z - bowl.bounds()[0, 2] + 0.001
    scene = Scene(
        (
            PlacedObject(bowl, (0.55, 0.0, z_bowl), (0, 0, 0, 1)),
            PlacedObject(
                ball, (0.55 + bowl.bounds()[1, 0] * 0.5, 0.0, z_bowl + 0.12), (0, 0, 0, 1)
            ),
        )
    )
    model = physics.compile_spec(scenes.build_spec(scene))
    data = mujoco.MjData(model)
    mujoco.mj_step(model, data, 1000)
    ball_pos, _ = physics.free_joint_pose(model, data, "obj_ball")
    bowl_pos, _ = physics.free_joint_pose(model, data, "obj_bowl")
    assert np.hypot(ball_pos[0] - bowl_pos[0], ball_pos[1] - bowl_pos[1]) < bowl.bounds()[1, 0]
    assert ball_pos[2] > physics.TABLE_TOP_Z + 0.01


def test_redrawn_physics_keeps_the_shape_and_draws_mass_and_friction_anew(tmp_path) -> None:
    obj = objects.make_object("procedural", np.random.default_rng(3))
    rng = np.random.default_rng(4)
    drawn = [objects.redraw_physics(obj, rng) for _ in range(5)]
    assert all(d.geoms == obj.geoms and d.name == obj.name for d in drawn)
    assert len({d.friction for d in drawn}) == 5 and len({d.mass for d in drawn}) > 1
    assert all(0.3 <= d.friction <= 1.0 for d in drawn)  # the procedural class's range
    assert all(objects.MASS_RANGE[0] <= d.mass <= objects.MASS_RANGE[1] for d in drawn)
    path = tmp_path / "box.stl"
    trimesh.creation.box((0.1, 0.06, 0.04)).export(path)
    mesh = objects.object_from_mesh(path, mass=0.3, friction=0.6)
    assert objects.redraw_physics(mesh, rng) == mesh  # no class to draw from: as it is


def test_mesh_object_is_its_convex_hull(tmp_path) -> None:
    path = tmp_path / "box.stl"
    trimesh.creation.box((0.1, 0.06, 0.04)).export(path)
    obj = objects.object_from_mesh(path, mass=0.3, friction=0.6)
    assert len(obj.geoms) == 1 and obj.geoms[0].kind == "mesh"
    assert np.allclose(obj.bounds()[1] - obj.bounds()[0], (0.1, 0.06, 0.04))
    assert shapes.geom_volume(obj.geoms[0]) == pytest.approx(0.1 * 0.06 * 0.04)


def test_mesh_parts_become_one_convex_geom_each(tmp_path) -> None:
    a = trimesh.creation.box((0.1, 0.02, 0.02))
    b = trimesh.creation.box((0.02, 0.1, 0.02))
    b.apply_translation((0.06, 0.0, 0.0))
    path = tmp_path / "ell.obj"
    trimesh.util.concatenate([a, b]).export(path)
    assert len(objects.object_from_mesh(path, mass=0.2, split=True).geoms) == 2
    pa, pb = tmp_path / "a.stl", tmp_path / "b.stl"
    a.export(pa)
    b.export(pb)
    assert len(objects.object_from_mesh([pa, pb], mass=0.2).geoms) == 2


def test_bad_meshes_are_typed_errors(tmp_path) -> None:
    with pytest.raises(ObjectError, match="unsupported"):
        objects.object_from_mesh(tmp_path / "x.txt", mass=0.1)
    with pytest.raises(ObjectError, match="cannot read"):
        objects.object_from_mesh(tmp_path / "missing.stl", mass=0.1)
    with pytest.raises(ObjectError, match="positive mass"):
        trimesh.creation.box((0.1, 0.1, 0.1)).export(tmp_path / "ok.stl")
        objects.object_from_mesh(tmp_path / "ok.stl", mass=0.0)
