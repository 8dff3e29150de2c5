"""Scenes: reproducible from a seed, clutter is close together, JSON round trip, bad files."""

from __future__ import annotations

import json

import numpy as np
import pytest

from stair_grasp.simulator import scenes
from stair_grasp.simulator.errors import ObjectsLeftError, SceneError


def test_single_object_scene_is_reproducible_from_its_seed() -> None:
    a = scenes.single_object_scene(11)
    assert a == scenes.single_object_scene(11)
    assert a != scenes.single_object_scene(12)
    (p,) = a.objects
    assert scenes.WORKSPACE_X[0] - 0.05 < p.position[0] < scenes.WORKSPACE_X[1] + 0.05
    assert scenes.WORKSPACE_Y[0] - 0.05 < p.position[1] < scenes.WORKSPACE_Y[1] + 0.05


def test_an_object_that_leaves_the_table_while_settling_is_drawn_again() -> None:
    classes = ("plate", "bowl", "block", "procedural", "column")
    first = scenes.single_object_scene(11169, classes, settle=False)  # a seed whose first leaves
    with pytest.raises(ObjectsLeftError, match="left the workspace as it settled"):
        scenes.settle_scene(first)
    (p,) = scenes.single_object_scene(11169, classes).objects
    assert p.obj != first.objects[0].obj
    assert scenes.WORKSPACE_X[0] - 0.05 < p.position[0] < scenes.WORKSPACE_X[1] + 0.05


def test_clutter_has_more_than_five_objects_close_together() -> None:
    scene = scenes.clutter_scene(3)
    assert scene == scenes.clutter_scene(3)
    assert len(scene.objects) > 5 and scene.kind == "clutter"
    xy = np.array([p.position[:2] for p in scene.objects])
    gaps = np.linalg.norm(xy[:, None] - xy[None], axis=-1)
    assert gaps.max() < 0.45
    assert np.sort(gaps, axis=1)[:, 1].max() < 0.2  # everyone has a neighbour near by
    assert len({p.obj.name for p in scene.objects}) == len(scene.objects)


def test_settled_objects_are_at_rest_on_the_table() -> None:
    scene = scenes.clutter_scene(5)
    again = scenes.settle_scene(scene, max_time=0.5)
    for a, b in zip(scene.objects, again.objects, strict=True):
        assert np.allclose(a.position, b.position, atol=0.01)


def test_json_round_trip(tmp_path) -> None:
    scene = scenes.clutter_scene(2)
    path = tmp_path / "scene.json"
    scenes.save_scene(scene, path)
    assert scenes.load_scene(path) == scene
    assert json.loads(path.read_text())["format"] == scenes.SCENE_FORMAT


def test_too_few_clutter_objects_is_a_typed_error() -> None:
    with pytest.raises(SceneError, match="at least"):
        scenes.clutter_scene(0, n_objects=3)


@pytest.mark.parametrize(
    ("edit", "message"),
    [
        (lambda d: d.update(format="other"), "not a scene"),
        (lambda d: d.update(version=99), "version"),
        (lambda d: d["objects"][0].pop("mass"), "mass"),
        (lambda d: d["objects"][0].update(position=[0.0, "x", 0.0]), "invalid scene"),
        (lambda d: d["objects"][0]["geoms"][0].update(kind="torus"), "unknown geom kind"),
        (lambda d: d["objects"][0].update(mass=-1.0), "positive mass"),
    ],
)
def test_malformed_scene_files_raise_scene_error(tmp_path, edit, message) -> None:
    d = scenes.scene_to_dict(scenes.single_object_scene(1, settle=False))
    edit(d)
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(d))
    with pytest.raises(SceneError, match=message):
        scenes.load_scene(path)


def test_unreadable_scene_file_is_a_typed_error(tmp_path) -> None:
    (tmp_path / "x.json").write_text("{not json")
    with pytest.raises(SceneError, match="cannot read"):
        scenes.load_scene(tmp_path / "x.json")
    with pytest.raises(SceneError, match="cannot read"):
        scenes.load_scene(tmp_path / "missing.json")
