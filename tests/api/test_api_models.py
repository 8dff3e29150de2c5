"""The API's request and response models against the bus schemas they mirror."""

from __future__ import annotations

import typing

from stair_grasp import schemas
from stair_grasp.api import models


def test_the_api_statuses_and_stages_are_those_of_the_schemas() -> None:
    assert typing.get_args(models.Status) == tuple(schemas.JOB_STATUSES)
    assert typing.get_args(models.Stage) == tuple(schemas.JOB_STAGES)
