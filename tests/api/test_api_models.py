"""The API's request and response models against the bus schemas they mirror."""

from __future__ import annotations

import typing

import numpy as np

from stair_grasp import schemas
from stair_grasp.api import models


def test_the_api_statuses_and_stages_are_those_of_the_schemas() -> None:
    assert typing.get_args(models.Status) == tuple(schemas.JOB_STATUSES)
    assert typing.get_args(models.Stage) == tuple(schemas.JOB_STAGES)


def test_a_held_grasp_is_written_as_version_1_and_a_pinch_with_its_descent() -> None:
    pose = schemas.Pose(position=np.array([0.6, 0.0, 0.02]), quaternion=np.array([0, 1.0, 0, 0]))
    held = schemas.Grasp(rank=1, score=0.7, palm_pose=pose, spread=0.0, preshape=0.6)
    pinch = schemas.Grasp(rank=1, score=0.7, palm_pose=pose, spread=0.0, preshape=1.2,
                          descent=0.025)  # fmt: skip
    assert "descent" not in models.GraspOut(**held.to_json()).model_dump()
    assert models.GraspOut(**pinch.to_json(2)).model_dump()["descent"] == 0.025
