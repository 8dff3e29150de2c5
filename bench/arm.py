"""Benchmark of the arm driver against the MuJoCo simulator over CAN (socketcand on loopback).

Two processes, as deployed: the simulator's (World, virtual pucks, socketcand server) and this one
(the driver's 500 Hz loop, with the sim profile's settings). Prints, over a 60 s hold: loop rate,
period jitter, missed deadlines, the palm's drift (Pinocchio FK of the encoder positions) over its
first 10 s and over all of it, garbage collections in the driver's process; then the same loop
figures and the tracking error (the driver's reported maximum, the sampled maximum and RMS) of a
multi-joint trajectory, the raw CAN round trip of one group GET P (7 replies), and how the physics
kept time: simulated against wall seconds, seconds skipped ahead, control cycles stepped in
lockstep. `--lockstep off` leaves the physics thread alone to keep real time, `period`
(default) steps exactly one control period per cycle, `elapsed` the driver's time since its previous
cycle (services/simulator/world.py), to compare them under the same machine load. `--sensors`
adds the simulator's own camera load (ToF and stereo rendered at their default rates, as the
service's sensor feed does).

    python bench/arm.py [--hold 60] [--drift-window 10] [--rounds 1000]
        [--lockstep period|elapsed|off] [--sensors] [--floor]
        [--scheduling fifo:10|nice:-10|''] [--sim-scheduling ...]

`--scheduling` is the control thread's (default: the driver's own, SCHED_FIFO 10);
`--sim-scheduling` the simulator's CAN thread's (default: the simulator service's, SCHED_FIFO 10;
'' leaves it as it is). The simulator's replies clock every cycle (lockstep); on a robot the pucks
are hardware. `--floor` then runs a bare sleep loop as
long as the hold, scheduled as the control thread: the deadlines it misses are the machine's
(other processes, the hypervisor's CPU steal), not the driver's.
"""

from __future__ import annotations

import argparse
import dataclasses
import gc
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
from stair_grasp.arm_driver.control import CommandUpdate, ControlLoop
from stair_grasp.arm_driver.driver import ArmDriver
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.arm_driver.trajectory import plan
from stair_grasp.common import barrett as bt
from stair_grasp.common import scheduling
from stair_grasp.common.robot import params
from stair_grasp.common.robot.model import arm_model, fk_palm
from stair_grasp.deploy.launcher import load_profile
from stair_grasp.simulator.sensors import default_rig
from stair_grasp.simulator.service import SimSettings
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


def simulator(
    address: Connection, stop: EventType, lockstep: str, sensors: bool, sched: str
) -> None:
    """The simulator's side: MuJoCo world, virtual pucks, socketcand server (a child process);
    sends its address, then, once stopped, how its physics kept time. `sched` is given to the
    socketcand server's CAN thread, as the simulator service does."""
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
    with SocketcandServer(pucks, port=0, scheduling=sched) as server:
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


def trajectory_time(loop: ControlLoop, seq: int, seq0: int, t0: float) -> float:
    """The trajectory's time at a state: cycles since it started ("cycles" clock) or wall time."""
    if loop.settings.trajectory_clock == "cycles":
        return (seq - seq0) * loop.settings.period
    return time.monotonic() - t0


def track(driver: ArmDriver) -> tuple[float, float, float, float, str]:
    """Run a 7-joint trajectory; (max error the driver reported, max and RMS error of the states
    sampled meanwhile, final error) in rad, and its final state."""
    assert driver.loop is not None
    loop = driver.loop
    updates: list[CommandUpdate] = []
    loop.on_update = updates.append
    q0 = loop.state().positions
    goal = q0 + np.array([0.5, 0.3, 0.3, -0.4, 0.5, 0.4, 0.5])
    waypoints = np.stack([q0, 0.5 * (q0 + goal) + 0.1, goal])
    traj = plan(
        np.array([0.0, 1.0, 2.0]), waypoints, params.WAM_MAX_VELOCITY, params.WAM_MAX_ACCELERATION
    )
    loop.heartbeat()
    seq0, t0 = loop.cycles, time.monotonic()
    loop.run_trajectory("bench", traj)
    errors = []
    while not any(u.state in ("succeeded", "aborted", "canceled") for u in updates):
        loop.heartbeat()
        time.sleep(0.01)
        state = loop.state()
        t = trajectory_time(loop, state.seq, seq0, t0)
        if state.active_command == "bench" and t <= traj.duration:
            desired, _, _ = traj.sample(t)
            errors.append(np.abs(desired - state.positions).max())
        if time.monotonic() - t0 > 2 * traj.duration + 5.0:
            break
    final = float(np.abs(loop.state().positions - goal).max())
    e = np.array(errors or [np.nan])  # none: the motion ended before the first sample
    last = updates[-1] if updates else None
    return (
        last.max_error if last is not None else np.nan,
        float(e.max()),
        float(np.sqrt((e**2).mean())),
        final,
        last.state if last is not None else "none",
    )


def hold(loop: ControlLoop, seconds: float, window: float) -> tuple[float, float]:
    """Hold for `seconds`, sampling the arm's state at 50 Hz; the palm's largest distance (m,
    Pinocchio FK of the encoder positions) from where it was at the start, within the first
    `window` seconds and over the whole hold."""
    model = arm_model()
    p0 = fk_palm(model, loop.state().positions).translation
    t0 = time.monotonic()
    drift_window = drift_all = 0.0
    while (now := time.monotonic()) - t0 < seconds:
        time.sleep(0.02)
        d = float(np.linalg.norm(fk_palm(model, loop.state().positions).translation - p0))
        drift_all = max(drift_all, d)
        if now - t0 <= window:
            drift_window = drift_all
    return drift_window, drift_all


def sim_settings(host: str, port: int) -> ArmDriverSettings:
    """The driver's settings as the sim profile runs it (`stair-grasp up`), on this server."""
    spec = next(s for s in load_profile("sim").services if s.name == "arm_driver")
    base = ArmDriverSettings.from_env(spec.env)
    return dataclasses.replace(base, can_host=host, can_port=port, wake_time=0.1)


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


def cpu_steal() -> float:
    """Seconds of CPU the hypervisor took from this VM so far, over all CPUs (/proc/stat's
    steal column; 0 where there is none)."""
    try:
        with open("/proc/stat") as f:
            fields = f.readline().split()
    except OSError:
        return 0.0
    return int(fields[8]) / os.sysconf("SC_CLK_TCK") if len(fields) > 8 else 0.0


def bare_loop(seconds: float, period: float, sched: str) -> tuple[int, int, float]:
    """The floor under the driver's loop on this machine: a thread scheduled as the control
    thread that only sleeps to each deadline for `seconds`; (cycles, cycles woken more than one
    period late, the longest period in s). No CAN, no simulator, no work: what it misses, the
    machine (other processes, the hypervisor) took."""
    out: list[tuple[int, int, float]] = []

    def run() -> None:
        scheduling.apply_to_this_thread(sched)
        deadline = last = time.monotonic()
        n = late = 0
        longest = 0.0
        end = deadline + seconds
        while deadline < end:
            deadline += period
            time.sleep(max(0.0, deadline - time.monotonic()))
            now = time.monotonic()
            late += now - deadline > period
            longest, last, n = max(longest, now - last), now, n + 1
            deadline = max(deadline, now - period)  # as the control loop: no catching up
        out.append((n, late, longest))

    thread = threading.Thread(target=run, name="bare-loop")
    thread.start()
    thread.join()
    return out[0]


STALL = 0.01  # s: a period this long is a stall of the whole thread, not jitter


class GcPauses:
    """Garbage collections in this process (the driver's) and how long each took, s."""

    def __init__(self) -> None:
        self.pauses: list[float] = []
        self._started = 0.0

    def __call__(self, phase: str, _info: dict[str, int]) -> None:
        if phase == "start":
            self._started = time.perf_counter()
        else:
            self.pauses.append(time.perf_counter() - self._started)

    def row(self) -> str:
        worst = max(self.pauses, default=0.0)
        return f"{len(self.pauses)} / {worst * 1e3:.2f}"


def cycle_rows(
    name: str, loop: ControlLoop, c0: int, m0: int, period: float
) -> list[tuple[str, str]]:
    """Rate, period and jitter of the cycles since cycle c0, and its missed deadlines."""
    n = loop.cycles - c0
    periods = np.array(list(loop.periods)[-n:])
    rows = [(f"{name}: {k}", v) for k, v in loop_stats(periods, period)]
    rows.append((f"{name}: missed deadlines", f"{loop.missed - m0} of {n}"))
    stalls = periods > STALL
    rows.append((f"{name}: periods over {STALL * 1e3:.0f} ms", str(int(stalls.sum()))))
    return rows


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--hold", type=float, default=60.0, help="seconds of holding to time")
    parser.add_argument(
        "--drift-window", type=float, default=10.0, help="seconds of the hold the drift is over"
    )
    parser.add_argument("--rounds", type=int, default=1000, help="raw CAN round trips")
    parser.add_argument(
        "--lockstep", choices=LOCKSTEP_MODES, default="period", help="how cycles clock the physics"
    )
    parser.add_argument("--sensors", action="store_true", help="render the cameras meanwhile")
    parser.add_argument(
        "--floor",
        action="store_true",
        help="then run a bare sleep loop as long as the hold, scheduled as the control thread",
    )
    parser.add_argument(
        "--scheduling",
        default=ArmDriverSettings.control_scheduling,
        help="the control thread's scheduling: fifo:<1-99>, nice:<-20..19> or '' (as it is)",
    )
    parser.add_argument(
        "--sim-scheduling",
        default=SimSettings.can_scheduling,
        help="the simulator's CAN thread's scheduling (the same forms)",
    )
    args = parser.parse_args()
    logging.basicConfig(level=logging.WARNING)
    sys.setswitchinterval(SWITCH_INTERVAL)
    load_before = os.getloadavg()[0]
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    ours, theirs = ctx.Pipe()
    sim = ctx.Process(
        target=simulator,
        args=(theirs, stop, args.lockstep, args.sensors, args.sim_scheduling),
        daemon=True,
    )
    sim.start()
    rows: list[tuple[str, str]] = []
    gc_pauses = GcPauses()
    try:
        host, port = ours.recv()
        settings = dataclasses.replace(sim_settings(host, port), control_scheduling=args.scheduling)
        with ArmDriver(settings) as driver:
            loop = driver.loop
            assert loop is not None
            if not driver.wait_active(5.0):
                print("the arm never became active", file=sys.stderr)
                return 1
            time.sleep(0.3)  # the catch of the arm that sank a little while braked
            gc.callbacks.append(gc_pauses)
            c0, m0, steal0 = loop.cycles, loop.missed, cpu_steal()
            drift_window, drift_all = hold(loop, args.hold, args.drift_window)
            rows += cycle_rows("hold", loop, c0, m0, settings.period)
            rows.append(
                ("hold: CPU steal by the hypervisor (ms)", f"{(cpu_steal() - steal0) * 1e3:.0f}")
            )
            rows += [
                (
                    f"hold: palm drift over {args.drift_window:.0f} s / {args.hold:.0f} s (mm)",
                    f"{drift_window * 1e3:.3f} / {drift_all * 1e3:.3f}",
                ),
                ("hold: GC runs / longest (ms)", gc_pauses.row()),
            ]
            c0, m0 = loop.cycles, loop.missed
            reported, max_e, rms_e, final_e, state = track(driver)
            gc.callbacks.remove(gc_pauses)
            rows += cycle_rows("track", loop, c0, m0, settings.period)
            rows += [
                ("track: outcome", state),
                ("track: max joint error reported by the driver (mrad)", f"{reported * 1e3:.2f}"),
                ("track: sampled max / RMS error (mrad)", f"{max_e * 1e3:.2f} / {rms_e * 1e3:.2f}"),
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
    if args.floor:
        steal0 = cpu_steal()
        n, late, longest = bare_loop(
            args.hold, 1.0 / ArmDriverSettings.control_rate, args.scheduling
        )
        rows += [
            ("floor: bare sleep loop, cycles woken > 1 period late", f"{late} of {n}"),
            ("floor: longest period (ms)", f"{longest * 1e3:.3f}"),
            ("floor: CPU steal by the hypervisor (ms)", f"{(cpu_steal() - steal0) * 1e3:.0f}"),
        ]
    what = f"{args.lockstep}{' + sensors' if args.sensors else ''}"
    rows.append(("lockstep", what))
    rows.append(
        ("scheduling: control thread / simulator", f"{args.scheduling!r} / {args.sim_scheduling!r}")
    )
    rows.append(
        ("load average (1 min) before / after", f"{load_before:.2f} / {os.getloadavg()[0]:.2f}")
    )
    rows.append(("targets", "500 Hz, period p99 <= 2.5 ms, no missed deadline in 60 s"))
    width = max(len(k) for k, _ in rows)
    print(f"{'measure'.ljust(width)}  value")
    for k, v in rows:
        print(f"{k.ljust(width)}  {v}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
