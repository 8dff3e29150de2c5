"""The API service's settings: one typed object, read once at start-up (environment STAIR_API_*).

Defaults: HTTP on 127.0.0.1:8765; the database, token and logs in the data directory
(`platformdirs.user_data_dir("stair-grasp")`, or STAIR_DATA_DIR, which the launcher sets).
"""

from __future__ import annotations

import os
from collections.abc import Mapping
from dataclasses import dataclass, field
from pathlib import Path

from stair_grasp.api.errors import SettingsError
from stair_grasp.common.runtime import DEFAULT_HTTP_PORT, default_data_dir
from stair_grasp.common.settings import env_values


@dataclass(frozen=True)
class ExecutiveSettings:
    """How long the executive waits for each exchange, and how it judges a lift. Seconds, metres."""

    scene_timeout: float = 10.0  # for a scene newer than the job's start
    complete_scene_wait: float = 2.0  # for one every sensor made, before a partial one will do
    #: A job's first try may plan on a scene captured up to this long before the request, if
    #: the arm has held still since before it was captured (stamps on one clock); 0: never.
    scene_max_age: float = 0.5
    plan_timeout: float = 30.0  # PlanRequest -> GraspList
    motion_timeout: float = 30.0  # MotionRequest -> MotionPlan
    motion_planning_time: float = 1.0  # given to the planner per grasp
    command_timeout: float = 3.0  # a JointTrajectory/HandCommand request's reply
    command_margin: float = 5.0  # beyond a trajectory's duration before it counts as stuck
    hand_timeout: float = 20.0  # for a hand command to finish (the first one initialises it)
    state_max_age: float = 0.5  # an ArmState older than this is not the arm's state
    arm_ready_timeout: float = 3.0  # for a faulted arm (e.g. just after a reset) to hold
    rebase_tolerance: float = 0.1  # rad: a segment starts where the arm is if this close
    lift_rebase_tolerance: float = 0.3  # rad: a lift fades out an offset this large (see _moves)
    settle_speed: float = 0.05  # rad/s: after a contact, a segment waits for joints this slow
    settle_timeout: float = 1.0  # for them to get there, before it starts anyway
    heartbeat_rate: float = 20.0  # Hz while the arm moves
    top_k: int = 10  # grasps asked of the planner
    pinches: bool = True  # pinch grasps too: the palm moves on while the hand closes
    retry_distance: float = 0.02  # m: a new try drops grasps this near (and within
    retry_angle: float = 0.35  # rad of) one that missed
    lift_height: float = 0.20
    empty_hand_margin: float = 0.15  # rad below full closure that counts as a blocked finger
    lift_min_blocked: int = 1  # blocked fingers the hand needs before lifting and after
    weigh_time: float = 0.3  # s of arm states at rest after the lift whose torques are averaged
    #: kg the arm must feel in the lifted hand (through the system, empty hands read -18 to +11 g
    #: and lifted 20-35 g markers 20-43 g; the simulator's objects weigh 20 g and more)
    verify_min_mass: float = 0.015
    verify_radius: float = 0.06  # around the grasp point, in the table plane
    verify_min_points: int = 20  # object points needed to judge the cloud
    verify_keep_fraction: float = 0.3  # at most this share of the object may remain on the table


@dataclass(frozen=True)
class ApiSettings:
    """Everything the API service is told."""

    host: str = "127.0.0.1"
    port: int = DEFAULT_HTTP_PORT
    data_dir: Path = field(default_factory=default_data_dir)
    db_path: Path | None = None  # default: <data_dir>/jobs.sqlite3
    token: str = ""  # a configured token is used as is and never written to disk
    token_path: Path | None = None  # default: <data_dir>/token
    required_services: tuple[str, ...] = ("perception", "grasp_planner", "arm_driver")
    access_log: bool = False  # a log line per HTTP request (the executive logs every job anyway)
    executive: ExecutiveSettings = field(default_factory=ExecutiveSettings)

    def __post_init__(self) -> None:
        if not 0 < self.port < 65536:
            raise SettingsError(f"port {self.port} outside 1..65535")
        if self.token and len(self.token) < 16:
            raise SettingsError("a configured token must have at least 16 characters")

    @property
    def database(self) -> Path:
        return self.db_path or self.data_dir / "jobs.sqlite3"

    @property
    def token_file(self) -> Path:
        return self.token_path or self.data_dir / "token"

    @classmethod
    def from_env(cls, env: Mapping[str, str] | None = None) -> ApiSettings:
        """Settings from STAIR_API_<FIELD> (and STAIR_EXEC_<FIELD> for the executive)."""
        source = os.environ if env is None else env
        values = env_values(cls, "STAIR_API_", source, SettingsError)
        if "STAIR_DATA_DIR" in source and "data_dir" not in values:
            values["data_dir"] = Path(source["STAIR_DATA_DIR"])
        executive = env_values(ExecutiveSettings, "STAIR_EXEC_", source, SettingsError)
        return cls(**values, executive=ExecutiveSettings(**executive))
