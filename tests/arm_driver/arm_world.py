"""The MuJoCo simulator's side of the arm driver's integration tests, in a process of its own.

`WorldProcess` starts what the simulator service runs (services/simulator/service.py): the World,
its virtual pucks clocked by the world's simulated time and stepping it in lockstep with the
driver's control cycles, the socketcand server, the physics thread. The driver under test runs in
the test's process and reaches it over real CAN frames (python-can socketcand on loopback).
Optionally the driver's connection goes through a `CanCable`, a TCP relay the test can cut. The
test asks the simulator for ground truth over a pipe: `state`, `contacts`, `cut`.
"""

from __future__ import annotations

import dataclasses
import multiprocessing as mp
import selectors
import socket
import sys
import threading
import time
from multiprocessing.connection import Connection
from multiprocessing.synchronize import Event as EventType
from typing import Any

import numpy as np

from stair_grasp.arm_driver.__main__ import SWITCH_INTERVAL
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.common.barrett_properties import Prop
from stair_grasp.deploy.launcher import load_profile
from stair_grasp.simulator.scenes import Scene

START_TIMEOUT = 60.0  # s for the simulator process to come up on a loaded machine
ASK_TIMEOUT = 10.0


def sim_profile_settings(host: str, port: int) -> ArmDriverSettings:
    """The driver's settings as `stair-grasp up` runs it against the simulator (the sim profile's
    STAIR_ARM_* variables), on this CAN server, with a short wake-up."""
    spec = next(s for s in load_profile("sim").services if s.name == "arm_driver")
    settings = ArmDriverSettings.from_env(spec.env)
    return dataclasses.replace(settings, can_host=host, can_port=port, wake_time=0.05)


class CanCable:
    """A TCP relay in front of the socketcand server: the CAN cable between host and pucks.
    `cut()` makes it drop every byte both ways from then on, the connections left open (a cut
    cable gives no notice: no replies come, that is all)."""

    def __init__(self, target: tuple[str, int]) -> None:
        self.target = target
        self._listener = socket.create_server(("127.0.0.1", 0))
        self._listener.setblocking(False)
        self._sel = selectors.DefaultSelector()
        self._sel.register(self._listener, selectors.EVENT_READ)
        self._peers: dict[socket.socket, socket.socket] = {}
        self._cut = threading.Event()
        self._stop = threading.Event()
        self._thread = threading.Thread(target=self._run, name="can-cable", daemon=True)
        self._thread.start()

    @property
    def address(self) -> tuple[str, int]:
        host, port = self._listener.getsockname()[:2]
        return host, port

    def cut(self) -> float:
        """Cut the cable; the time.monotonic() it happened (CLOCK_MONOTONIC: any process's)."""
        self._cut.set()
        return time.monotonic()

    def close(self) -> None:
        self._stop.set()
        self._thread.join(timeout=2.0)
        for sock in [self._listener, *self._peers]:
            sock.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            for key, _events in self._sel.select(0.05):
                sock = key.fileobj
                assert isinstance(sock, socket.socket)
                if sock is self._listener:
                    self._accept()
                elif sock in self._peers:
                    self._forward(sock)

    def _accept(self) -> None:
        try:
            client, _ = self._listener.accept()
        except BlockingIOError:
            return
        upstream = socket.create_connection(self.target)
        for s in (client, upstream):
            s.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
            self._sel.register(s, selectors.EVENT_READ)
        self._peers[client], self._peers[upstream] = upstream, client

    def _forward(self, sock: socket.socket) -> None:
        try:
            data = sock.recv(65536)
        except OSError:
            data = b""
        peer = self._peers[sock]
        if not data:  # one side hung up: so does the other
            for s in (sock, peer):
                self._sel.unregister(s)
                self._peers.pop(s, None)
                s.close()
            return
        if not self._cut.is_set():
            peer.sendall(data)


def _answer(conn: Connection, world: Any, pucks: Any, cable: CanCable | None) -> None:
    """Serve the test's questions about the simulated world until the pipe closes."""
    while True:
        try:
            question, *args = conn.recv()
        except (EOFError, OSError):
            return
        if question == "state":
            with world.lock:
                answer: Any = {
                    "q": world.joint_positions(),
                    "qd": world.joint_velocities(),
                    "clock": world.clock(),
                    "safety_mode": int(pucks.safety.values[Prop.MODE]),
                    "fault": pucks.fault,
                    "host_cycles": pucks.cycles,
                    "objects": world.object_poses(),
                }
        elif question == "contacts":
            answer = _bodies_touching(world, args[0])
        elif question == "cut":
            answer = cable.cut() if cable is not None else None
        else:
            answer = ValueError(f"unknown question {question!r}")
        conn.send(answer)


def _bodies_touching(world: Any, object_name: str) -> list[str]:
    """Names of the bodies whose geoms touch the object `object_name` now."""
    import mujoco

    m, d = world.model, world.data
    with world.lock:
        body = m.body(f"obj_{object_name}").id
        out = set()
        for c in d.contact[: d.ncon]:
            b1, b2 = m.geom_bodyid[c.geom1], m.geom_bodyid[c.geom2]
            if body in (b1, b2):
                other = b2 if b1 == body else b1
                out.add(mujoco.mj_id2name(m, mujoco.mjtObj.mjOBJ_BODY, other))
    return sorted(out)


def serve_world(
    q0: np.ndarray, scene: Scene | None, cable: bool, conn: Connection, stop: EventType
) -> None:
    """The simulator as its service builds it (no bus, no cameras), in this process until `stop`;
    sends the CAN address the driver must use, then answers `conn`."""
    sys.setswitchinterval(SWITCH_INTERVAL)
    from stair_grasp.simulator.pucks import PuckSettings, VirtualPucks
    from stair_grasp.simulator.socketcand_server import SocketcandServer
    from stair_grasp.simulator.world import World

    world = World(scene)
    world.reset_state(q0)
    pucks = VirtualPucks(
        world,
        world,
        PuckSettings(wake_time=0.02, auto_activate_after=0.1),
        clock=world.clock,
        on_cycle=world.control_cycle,
        boot_clock=time.monotonic,
    )
    with SocketcandServer(pucks, port=0) as server:
        relay = CanCable(server.address) if cable else None
        conn.send(relay.address if relay is not None else server.address)
        threading.Thread(target=_answer, args=(conn, world, pucks, relay), daemon=True).start()
        try:
            world.run_realtime(stop)
        finally:
            if relay is not None:
                relay.close()


class WorldProcess:
    """The simulator process, seen from the test: its CAN address and its ground truth."""

    def __init__(self, q0: np.ndarray, scene: Scene | None = None, cable: bool = False) -> None:
        ctx = mp.get_context("spawn")
        self._stop = ctx.Event()
        self._conn, theirs = ctx.Pipe()
        self._proc = ctx.Process(
            target=serve_world, args=(q0, scene, cable, theirs, self._stop), daemon=True
        )
        self._proc.start()
        if not self._conn.poll(START_TIMEOUT):
            self.close()
            raise RuntimeError("the simulator process did not start")
        self.address: tuple[str, int] = self._conn.recv()

    def ask(self, question: str, *args: object) -> Any:
        self._conn.send((question, *args))
        if not self._conn.poll(ASK_TIMEOUT):
            raise RuntimeError(f"the simulator did not answer {question!r}")
        answer = self._conn.recv()
        if isinstance(answer, Exception):
            raise answer
        return answer

    def close(self) -> None:
        self._stop.set()
        self._proc.join(timeout=5.0)
        if self._proc.is_alive():
            self._proc.kill()
            self._proc.join()
