"""The arm driver's bus interface over real Zenoh (an in-process router) and real CAN frames."""

from __future__ import annotations

import threading
import time

import numpy as np
import pytest
from arm_fakes import SimBus, fake_gravity
from helpers import wait_until

from stair_grasp.arm_driver.service import ArmService
from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.common.robot import params
from stair_grasp.schemas import (
    ArmState,
    CommandStatus,
    EStop,
    HandCommand,
    Heartbeat,
    JointTrajectory,
    keys,
)

pytestmark = pytest.mark.integration


def test_service_publishes_state_and_runs_commands(sim_bus: SimBus, bus_config: BusConfig) -> None:
    service = ArmService(sim_bus.settings, bus_config, gravity=fake_gravity)
    stop = threading.Event()
    runner = threading.Thread(target=service.run, args=(stop,), daemon=True)
    runner.start()
    states: list[ArmState] = []
    statuses: list[CommandStatus] = []
    with Bus("api", bus_config) as client:
        client.subscribe(keys.ARM_STATE, ArmState, states.append, queue_size=256)
        client.subscribe(keys.ARM_STATUS, CommandStatus, statuses.append, queue_size=64)
        try:
            assert wait_until(lambda: bool(states) and states[-1].mode == "hold", 5.0)
            t0, n0 = time.monotonic(), len(states)
            time.sleep(0.5)
            rate = (len(states) - n0) / (time.monotonic() - t0)
            assert rate >= 100, rate
            q0 = states[-1].positions
            goal = q0 + np.array([0.2, 0, 0, 0.1, 0, 0, 0])
            traj = JointTrajectory(
                id="t1", times=np.array([0.0, 0.6]), positions=np.stack([q0, goal])
            )
            beats = client.publisher(keys.EXECUTIVE_HEARTBEAT, Heartbeat)
            reply = client.request(keys.ARM_TRAJECTORY, traj, CommandStatus)
            assert reply.state == "accepted", reply
            assert "slower than asked" in reply.reason  # 0.2 rad from rest to rest in 0.6 s
            for i in range(200):  # the arm's clock is the loop's cycles: a loaded host slows it
                beats.put(Heartbeat(stamp=time.time(), seq=i, source="api"))
                if any(s.id == "t1" and s.state == "succeeded" for s in statuses):
                    break
                time.sleep(0.05)
            assert any(s.id == "t1" and s.state == "succeeded" for s in statuses), statuses
            assert any(s.id == "t1" and s.state == "executing" for s in statuses)
            far = JointTrajectory(
                id="t2", times=np.array([0.0, 1.0]), positions=np.stack([q0 + 1, goal])
            )
            refused = client.request(keys.ARM_TRAJECTORY, far, CommandStatus)
            assert refused.state == "refused" and "starts" in refused.reason
            done = next(s for s in statuses if s.id == "t1" and s.state == "succeeded")
            assert done.max_error > 0.0  # the tracking error is reported with the outcome
            here = states[-1].positions
            beyond = here.copy()
            beyond[3] = params.WAM_UPPER[3] + 0.2
            through = JointTrajectory(
                id="t3", times=np.array([0.0, 1.0, 2.0]), positions=np.stack([here, beyond, here])
            )
            refused = client.request(keys.ARM_TRAJECTORY, through, CommandStatus)
            assert refused.state == "refused" and "limits of joint 4" in refused.reason
            close = client.request(
                keys.ARM_HAND, HandCommand(id="h1", action="close"), CommandStatus
            )
            assert close.state == "accepted"
            assert wait_until(
                lambda: any(s.id == "h1" and s.state == "succeeded" for s in statuses), 8.0
            )
            assert states[-1].hand[0] > 2.0
            assert service.bus.health.snapshot().state == "ok"
            assert service.bus.health.counts()["trajectories_refused"] == 2
            client.publisher(keys.ARM_ESTOP, EStop).put(
                EStop(stamp=time.time(), source="test", reason="button")
            )
            assert wait_until(lambda: states[-1].mode == "estop", 2.0)
            # the health follows the state it was published with, a moment later
            assert wait_until(lambda: service.bus.health.snapshot().state == "degraded", 2.0)
            assert service.bus.health.snapshot().detail == "arm estop"
        finally:
            stop.set()
            runner.join(timeout=3.0)
            service.close()
