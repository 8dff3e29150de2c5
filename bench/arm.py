"""Benchmark of the arm driver against the MuJoCo simulator over CAN (socketcand on loopback).

Two processes, as deployed: the simulator's (World, virtual pucks, socketcand server) and this one
(the driver's 500 Hz loop). Prints loop rate, period jitter, missed deadlines, tracking error of a
multi-joint trajectory, the raw CAN round trip of one group GET P (7 replies), and how the physics
kept time: simulated against wall seconds, seconds skipped ahead, control cycles stepped in
lockstep. `--lockstep off` leaves the physics thread alone to keep real time, `period`
(default) steps exactly one control period per cycle, `elapsed` the driver's time since its previous
cycle (services/simulator/world.py), to compare them under the same machine load. `--sensors`
adds the simulator's own camera load (ToF and stereo rendered at their default rates, as the
service's sensor feed does).

    python bench/arm.py [--hold 2] [--rounds 1000] [--lockstep period|elapsed|off] [--sensors]
"""

from __future__ import annotations

import argparse
import logging
import multiprocessing as mp
import os
import sys
import threading
import time
from multiprocessing.connection import Connection
from multiprocessing.synchronize import Event as EventType

import can
import numpy as np

from stair_grasp.arm_driver.__main__ import SWITCH_INTERVAL
from stair_grasp.arm_driver.control import CommandUpdate
from stair_grasp.arm_driver.driver import ArmDriver
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.arm_driver.trajectory import plan
from stair_grasp.common import barrett as bt
from stair_grasp.common.robot import params
from stair_grasp.simulator.sensors import default_rig
from stair_grasp.simulator.world import LOCKSTEP_MODES, World, WorldSettings


def render(world: World, stop: threading.Event) -> int:
    """Render the ToF camera and the stereo pair at their default rates until `stop`; frames."""
    rig = default_rig(world.model)
    periods = {"tof": 1.0 / rig.tof.settings.rate_hz, "stereo": 1.0 / rig.stereo.settings.rate_hz}
    due = dict.fromkeys(periods, time.monotonic())
    frames = 0
    try:
        while not stop.is_set():
            for name, period in periods.items():
                if time.monotonic() >= due[name]:
                    due[name] += period
                    camera = rig.tof if name == "tof" else rig.stereo
                    camera.capture(world.data, lock=world.lock)
                    frames += 1
            stop.wait(max(0.0, min(due.values()) - time.monotonic()))
    finally:
        rig.close()
    return frames


def simulator(address: Connection, stop: EventType, lockstep: str, sensors: bool) -> None:
    """The simulator's side: MuJoCo world, virtual pucks, socketcand server (a child process);
    sends its address, then, once stopped, how its physics kept time."""
    sys.setswitchinterval(SWITCH_INTERVAL)
    logging.basicConfig(
        level=logging.ERROR
    )  # the heartbeat fault when the driver leaves is expected
    from stair_grasp.simulator.pucks import PuckSettings, VirtualPucks
    from stair_grasp.simulator.socketcand_server import SocketcandServer

    world = World(settings=WorldSettings(lockstep=lockstep))
    world.reset_state(params.WAM_READY)
    pucks = VirtualPucks(
        world,
        world,
        PuckSettings(auto_activate_after=0.2),
        clock=world.clock,
        on_cycle=world.control_cycle,
        boot_clock=time.monotonic,
    )
    done = threading.Event()
    frames: list[int] = []
    cameras = threading.Thread(target=lambda: frames.append(render(world, done)), daemon=True)
    with SocketcandServer(pucks, port=0) as server:
        address.send(server.address)
        if sensors:
            cameras.start()
        wall0, sim0 = time.monotonic(), world.clock()
        world.run_realtime(stop)
        done.set()
        if sensors:
            cameras.join()
        address.send(
            {
                "wall": time.monotonic() - wall0,
                "sim": world.clock() - sim0,
                "skipped": world.skipped,
                "lockstep cycles": world.cycles,
                "host cycles": pucks.cycles,
                "frames": frames[0] if frames else 0,
            }
        )


def loop_stats(periods: np.ndarray, period: float) -> list[tuple[str, str]]:
    jitter = np.abs(periods - period)
    p50, p99, worst = np.median(periods), np.percentile(periods, 99), periods.max()
    return [
        ("loop rate (Hz)", f"{1.0 / periods.mean():.1f}"),
        ("period p50 / p99 / max (ms)", f"{p50 * 1e3:.3f} / {p99 * 1e3:.3f} / {worst * 1e3:.3f}"),
        ("jitter p99 (ms)", f"{np.percentile(jitter, 99) * 1e3:.3f}"),
    ]


def track(driver: ArmDriver) -> tuple[float, float, float, str]:
    """Run a 7-joint trajectory; (max error, RMS error, final error) in rad and its final state."""
    assert driver.loop is not None
    updates: list[CommandUpdate] = []
    driver.loop.on_update = updates.append
    q0 = driver.loop.state().positions
    goal = q0 + np.array([0.5, 0.3, 0.3, -0.4, 0.5, 0.4, 0.5])
    waypoints = np.stack([q0, 0.5 * (q0 + goal) + 0.1, goal])
    traj = plan(
        np.array([0.0, 1.0, 2.0]), waypoints, params.WAM_MAX_VELOCITY, params.WAM_MAX_ACCELERATION
    )
    driver.loop.heartbeat()
    driver.loop.run_trajectory("bench", traj)
    errors = []
    t0 = time.monotonic()
    while not any(u.state in ("succeeded", "aborted", "canceled") for u in updates):
        driver.loop.heartbeat()
        time.sleep(0.01)
        state = driver.loop.state()
        if state.active_command == "bench":
            desired, _, _ = traj.sample(time.monotonic() - t0)
            errors.append(np.abs(desired - state.positions).max())
        if time.monotonic() - t0 > traj.duration + 3.0:
            break
    final = float(np.abs(driver.loop.state().positions - goal).max())
    e = np.array(errors or [np.nan])  # none: the motion ended before the first sample
    return (
        float(e.max()),
        float(np.sqrt((e**2).mean())),
        final,
        updates[-1].state if updates else "none",
    )


def can_round_trip(host: str, port: int, rounds: int) -> np.ndarray:
    bus = can.Bus(interface="socketcand", channel="can0", host=host, port=port, tcp_tune=True)
    times = []
    try:
        for _ in range(rounds):
            t0 = time.perf_counter()
            bus.send(can.Message(arbitration_id=bt.GROUP_WAM, data=[48], is_extended_id=False))
            got = 0
            while got < 7:
                msg = bus.recv(timeout=0.01)
                if msg is None:
                    break
                got += bt.destination_of(msg.arbitration_id) == 0x403
            times.append(time.perf_counter() - t0)
    finally:
        bus.shutdown()
    return np.array(times)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hold", type=float, default=2.0, help="seconds of holding to time")
    parser.add_argument("--rounds", type=int, default=1000, help="raw CAN round trips")
    parser.add_argument(
        "--lockstep", choices=LOCKSTEP_MODES, default="period", help="how cycles clock the physics"
    )
    parser.add_argument("--sensors", action="store_true", help="render the cameras meanwhile")
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    sys.setswitchinterval(SWITCH_INTERVAL)
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    ours, theirs = ctx.Pipe()
    sim = ctx.Process(
        target=simulator, args=(theirs, stop, args.lockstep, args.sensors), daemon=True
    )
    sim.start()
    rows: list[tuple[str, str]] = []
    try:
        host, port = ours.recv()
        settings = ArmDriverSettings(can_host=host, can_port=port, wake_time=0.1)
        with ArmDriver(settings) as driver:
            assert driver.loop is not None
            if not driver.wait_active(5.0):
                print("the arm never became active", file=sys.stderr)
                return 1
            c0, m0, n0 = driver.loop.cycles, driver.loop.missed, len(driver.loop.periods)
            time.sleep(args.hold)
            periods = np.array(list(driver.loop.periods)[n0:])
            rows += [("hold: " + k, v) for k, v in loop_stats(periods, settings.period)]
            rows.append(
                (
                    "hold: missed deadlines",
                    f"{driver.loop.missed - m0} of {driver.loop.cycles - c0}",
                )
            )
            c0, m0, n0 = driver.loop.cycles, driver.loop.missed, len(driver.loop.periods)
            max_e, rms_e, final_e, state = track(driver)
            periods = np.array(list(driver.loop.periods)[n0:])
            rows += [("track: " + k, v) for k, v in loop_stats(periods, settings.period)]
            rows.append(
                (
                    "track: missed deadlines",
                    f"{driver.loop.missed - m0} of {driver.loop.cycles - c0}",
                )
            )
            rows += [
                ("track: outcome", state),
                ("track: max / RMS error (mrad)", f"{max_e * 1e3:.2f} / {rms_e * 1e3:.2f}"),
                ("track: final error (mrad)", f"{final_e * 1e3:.2f}"),
            ]
        rt = can_round_trip(host, port, args.rounds)
        rows.append(
            (
                "CAN GET P + 7 replies p50 / p99 (ms)",
                f"{np.median(rt) * 1e3:.3f} / {np.percentile(rt, 99) * 1e3:.3f}",
            )
        )
        stop.set()
        if ours.poll(10.0):
            kept = ours.recv()
            rows += [
                ("physics: simulated / wall time (s)", f"{kept['sim']:.2f} / {kept['wall']:.2f}"),
                ("physics: skipped ahead (s)", f"{kept['skipped']:.2f}"),
                (
                    "physics: lockstep cycles / host cycles",
                    f"{kept['lockstep cycles']} / {kept['host cycles']}",
                ),
                ("sensors: frames rendered", str(kept["frames"])),
            ]
    finally:
        stop.set()
        sim.join(timeout=5.0)
        if sim.is_alive():
            sim.kill()
    what = f"{args.lockstep}{' + sensors' if args.sensors else ''}"
    rows.append(("lockstep / load average (1 min)", f"{what} / {os.getloadavg()[0]:.1f}"))
    width = max(len(k) for k, _ in rows)
    print(f"{'measure'.ljust(width)}  value")
    for k, v in rows:
        print(f"{k.ljust(width)}  {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
