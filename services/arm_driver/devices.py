"""The devices on the bus: puck enumeration and wake-up, the safety module, the WAM, the hand.

Property ids are resolved per puck from its ROLE and VERS. Conversions (barrett-wam.md section 4):
joint position = M2JP · (2π / CTS) · motor counts; puck torque = diag(IPNM) · M2JPᵀ · joint torque.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Iterable, Mapping
from dataclasses import dataclass

import numpy as np

from stair_grasp.arm_driver.can_link import CanLink
from stair_grasp.arm_driver.errors import CanLinkError, DeviceError, StoppedError
from stair_grasp.common import barrett as bt
from stair_grasp.common.barrett_pendant import PendantState, decode_pendant
from stair_grasp.common.barrett_properties import Prop, property_id, property_table
from stair_grasp.common.robot import params

log = logging.getLogger(__name__)

TURN_OFF_TIME = 0.01  # s between waking two pucks (libbarrett)
ENUMERATE_TIMEOUT = 0.002
#: How long bring-up waits for a puck's STAT, first for all of them, then once more for the ones
#: that did not answer (a loaded host or a bus behind a socketcand link answers late).
STAT_TIMEOUT = 0.02
STAT_RETRY_TIMEOUT = 0.2


@dataclass(frozen=True)
class PuckInfo:
    """One awake puck: node id, firmware, role and the property table they select."""

    node: int
    vers: int
    role: int
    table: Mapping[Prop, int]

    def id(self, prop: Prop) -> int:
        try:
            return property_id(prop, self.table)
        except bt.PropertyError as exc:
            raise DeviceError(f"puck {self.node} (VERS {self.vers}): {exc}") from None


def find_pucks(
    link: CanLink, nodes: Iterable[int] = range(1, 32), timeout: float = ENUMERATE_TIMEOUT
) -> dict[int, int]:
    """STAT of every node that answers a GET STAT (id 5 on every firmware) within `timeout`."""
    found = {}
    for node in nodes:
        stat = link.try_get_property(node, 5, timeout)
        if stat is not None:
            found[node] = stat
    return found


def wake_pucks(
    link: CanLink, nodes: Iterable[int], wake_time: float, stop: threading.Event | None = None
) -> dict[int, PuckInfo]:
    """Wake the sleeping pucks among `nodes` (SET STAT=2), then read each one's VERS and ROLE;
    StoppedError if `stop` is set while they wake."""
    wanted = list(nodes)
    stats = find_pucks(link, wanted, STAT_TIMEOUT)
    missing = [n for n in wanted if n not in stats]
    if missing:
        stats |= find_pucks(link, missing, STAT_RETRY_TIMEOUT)
        missing = [n for n in wanted if n not in stats]
    if missing:
        raise DeviceError(f"no answer from pucks {missing}")
    asleep = [n for n in wanted if stats[n] != bt.Status.READY]
    for node in asleep:
        link.set_property(node, 5, int(bt.Status.READY))
        time.sleep(TURN_OFF_TIME)
    if asleep:
        log.info("waking pucks %s", asleep)
        if stop is None:
            time.sleep(wake_time)
        elif stop.wait(wake_time):
            raise StoppedError("stopped while the pucks woke")
    for node in asleep:
        stat = link.try_get_property(node, 5, 0.05)
        if stat != bt.Status.READY:
            raise DeviceError(f"puck {node} did not wake (STAT {stat})")
    infos = {}
    for node in wanted:
        vers, role = link.get_property(node, 0, 0.02), link.get_property(node, 1, 0.02)
        try:
            infos[node] = PuckInfo(node, vers, role, property_table(role, vers))
        except bt.PropertyError as exc:
            raise DeviceError(f"puck {node}: {exc}") from None
    return infos


class SafetyModule:
    """Node 10: its MODE, the limits set at start-up, zeroing and the one-shot IFAULT."""

    def __init__(self, link: CanLink, info: PuckInfo, timeout: float) -> None:
        if info.role & bt.ROLE_MASK != bt.Role.SAFETY:
            raise DeviceError(f"node {info.node} is not a safety module (ROLE {info.role})")
        self.link, self.info, self.timeout = link, info, timeout

    def _get(self, prop: Prop, timeout: float | None = None) -> int:
        node, prop_id = self.info.node, self.info.id(prop)
        return self.link.get_property(node, prop_id, timeout or self.timeout)

    def _set(self, prop: Prop, value: int) -> None:
        self.link.set_property(self.info.node, self.info.id(prop), value)

    def mode(self, timeout: float | None = None) -> bt.SafetyMode:
        """The safety module's MODE; CanLinkError without a reply within `timeout` (default: the
        property timeout; the control loop passes its own, shorter one)."""
        value = self._get(Prop.MODE, timeout)
        try:
            return bt.SafetyMode(value)
        except ValueError:
            raise DeviceError(f"safety module reports unknown MODE {value}") from None

    def estop(self) -> None:
        self._set(Prop.MODE, int(bt.SafetyMode.ESTOP))

    def idle(self) -> None:
        self._set(Prop.MODE, int(bt.SafetyMode.IDLE))

    def configure(self, torque: tuple[int, int], velocity: tuple[float, float]) -> dict[str, int]:
        """Set the torque (puck units) and velocity (m/s) warning/fault limits; read them back."""
        wanted = {
            Prop.TL1: torque[0],
            Prop.TL2: torque[1],
            Prop.VL1: round(velocity[0] * 4096),
            Prop.VL2: round(velocity[1] * 4096),
        }
        for prop, value in wanted.items():
            self._set(prop, value)
        got = {prop: self._get(prop) for prop in wanted}
        wrong = {p.value: (wanted[p], v) for p, v in got.items() if v != wanted[p]}
        if wrong:
            raise DeviceError(f"safety module kept other limits (wanted, got): {wrong}")
        return {p.value: v for p, v in got.items()}

    def pendant(self) -> PendantState:
        """The pendant's state (PEN): which of velocity, torque, voltage, heartbeat is at fault."""
        try:
            return decode_pendant(self._get(Prop.PEN))
        except bt.FrameError as exc:
            raise DeviceError(f"safety module: {exc}") from None

    def zeroed(self) -> bool:
        return bool(self._get(Prop.ZERO))

    def mark_zeroed(self) -> None:
        self._set(Prop.ZERO, 1)

    def ignore_next_velocity_fault(self) -> None:
        self._set(Prop.IFAULT, 1)

    def wait_for_mode(self, mode: bt.SafetyMode, timeout: float) -> bool:
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            if self.mode() == mode:
                return True
            time.sleep(0.02)
        return False


class Wam:
    """The seven WAM pucks: joint positions in, joint torques out, through the transmission."""

    NODES = params.WAM_PUCK_IDS

    def __init__(self, link: CanLink, infos: Mapping[int, PuckInfo], timeout: float) -> None:
        self.link, self.timeout = link, timeout
        self.infos = [infos[n] for n in self.NODES]
        ids = {(i.id(Prop.P), i.id(Prop.T), i.id(Prop.MODE)) for i in self.infos}
        if len(ids) != 1:
            raise DeviceError(f"WAM pucks disagree on property ids (mixed firmware): {ids}")
        self.p_id, self.t_id, self.mode_id = ids.pop()
        cts = np.array([link.get_property(n, i.id(Prop.CTS), timeout) for n, i in self._each()])
        ipnm = np.array([link.get_property(n, i.id(Prop.IPNM), timeout) for n, i in self._each()])
        pidx = [link.get_property(n, i.id(Prop.PIDX), timeout) for n, i in self._each()]
        if pidx != [1, 2, 3, 4, 1, 2, 3]:
            raise DeviceError(f"WAM pucks have PIDX {pidx}, expected 1,2,3,4,1,2,3")
        self.rad_per_count = params.WAM_M2JP * (2 * np.pi / cts)[None, :]  # joint rad per count
        self.ipnm = ipnm.astype(float)
        self.j2mp, self.m2jp = params.WAM_J2MP, params.WAM_M2JP

    def _each(self) -> Iterable[tuple[int, PuckInfo]]:
        return zip(self.NODES, self.infos, strict=True)

    def read_positions(self, timeout: float | None = None) -> np.ndarray | None:
        """Joint angles (7,) from one group GET P, or None if a puck did not answer in time."""
        replies = self.link.positions(bt.GROUP_WAM, self.p_id, self.NODES, timeout or self.timeout)
        if len(replies) < len(self.NODES):
            return None
        counts = np.array([replies[n][0] for n in self.NODES], dtype=float)
        q: np.ndarray = self.rad_per_count @ counts
        return q

    def puck_torques(self, tau: np.ndarray) -> list[int]:
        """Joint torques (7,) N m -> saturated puck torques, in puck order."""
        puck = self.ipnm * (self.m2jp.T @ np.asarray(tau, dtype=float))
        return [bt.saturate_torque(v) for v in puck]

    def send_torques(self, tau: np.ndarray) -> list[int]:
        """Two packed torque frames (0x401, 0x402); returns the puck torques sent."""
        puck = self.puck_torques(tau)
        with self.link.lock:
            for frame in bt.wam_torque_frames(puck, self.t_id):
                self.link.send(frame)
        return puck

    def idle(self) -> None:
        self.link.set_property(bt.GROUP_WAM, self.mode_id, int(bt.Mode.IDLE))

    def modes(self) -> list[int]:
        values = self.link.group_get(bt.GROUP_WAM, self.mode_id, self.NODES, self.timeout)
        return [values.get(n, -1) for n in self.NODES]

    def define_position(self, q: np.ndarray) -> None:
        """Zeroing: tell each puck that the arm is at joint angles q (SET P in motor counts)."""
        counts = np.linalg.solve(self.rad_per_count, np.asarray(q, dtype=float))
        for node, value in zip(self.NODES, counts, strict=True):
            self.link.set_property(node, self.p_id, round(float(value)))


class Hand:
    """The BarrettHand: four pucks (F1, F2, F3, spread) driven by CMD, M and MODE."""

    NODES = params.HAND_PUCK_IDS
    F_TSTOP, SPREAD_TSTOP = 50, 150

    def __init__(self, link: CanLink, infos: Mapping[int, PuckInfo], timeout: float) -> None:
        self.link, self.timeout = link, timeout
        self.infos = [infos[n] for n in self.NODES]
        info = self.infos[0]
        self.ids = {p: info.id(p) for p in (Prop.CMD, Prop.MODE, Prop.P, Prop.M, Prop.HOLD)}
        self.ids[Prop.TSTOP] = info.id(Prop.TSTOP)
        self.counts_per_rad = np.array(
            [params.FINGER_COUNTS_PER_RAD] * 3 + [params.SPREAD_COUNTS_PER_RAD]
        )
        self.holds = [link.get_property(n, self.ids[Prop.HOLD], timeout) for n in self.NODES]

    def _cmd(self, nodes: Iterable[int], command: bt.HandCommand) -> None:
        for node in nodes:
            self.link.set_property(node, self.ids[Prop.CMD], int(command))

    def initialize(self, timeout: float = 20.0) -> None:
        """HI on the fingers, wait; HI on the spread, wait (libbarrett Hand::initialize)."""
        for node, tstop in zip(self.NODES, (self.F_TSTOP,) * 3 + (self.SPREAD_TSTOP,), strict=True):
            self.link.set_property(node, self.ids[Prop.TSTOP], tstop)
        self._cmd(self.NODES[:3], bt.HandCommand.HI)
        if not self.wait_done(timeout):
            raise DeviceError("hand fingers did not finish initialising")
        self._cmd(self.NODES[3:], bt.HandCommand.HI)
        if not self.wait_done(timeout):
            raise DeviceError("hand spread did not finish initialising")

    def open(self) -> None:
        self._cmd(self.NODES[:3], bt.HandCommand.OPEN)

    def close(self) -> None:
        self._cmd(self.NODES[:3], bt.HandCommand.CLOSE)

    def move(self, spread: float | None = None, fingers: np.ndarray | None = None) -> None:
        """Move the spread and/or the three fingers' proximal joints to angles (rad)."""
        targets: dict[int, float] = {}
        if fingers is not None:
            targets.update(zip(self.NODES[:3], np.asarray(fingers, dtype=float), strict=True))
        if spread is not None:
            targets[self.NODES[3]] = float(spread)
        for node, rad in targets.items():
            counts = round(rad * self.counts_per_rad[self.NODES.index(node)])
            self.link.set_property(node, self.ids[Prop.M], counts)

    def stop(self) -> None:
        self.link.set_property(bt.GROUP_HAND, self.ids[Prop.MODE], int(bt.Mode.IDLE))

    def positions(self, timeout: float | None = None) -> np.ndarray | None:
        """[F1, F2, F3 proximal, spread] in radians, or None when a puck did not answer within
        `timeout` (default: the property timeout)."""
        replies = self.link.positions(
            bt.GROUP_HAND, self.ids[Prop.P], self.NODES, timeout or self.timeout
        )
        if len(replies) < len(self.NODES):
            return None
        counts = np.array([replies[n][0] for n in self.NODES], dtype=float)
        q: np.ndarray = counts / self.counts_per_rad
        return q

    def done(self) -> bool:
        """Every puck idle, or holding in PID mode (libbarrett Hand::doneMoving)."""
        modes = self.link.group_get(bt.GROUP_HAND, self.ids[Prop.MODE], self.NODES, self.timeout)
        if len(modes) < len(self.NODES):
            raise CanLinkError("hand pucks did not answer GET MODE")
        return all(
            modes[n] == bt.Mode.IDLE or (modes[n] == bt.Mode.PID and hold)
            for n, hold in zip(self.NODES, self.holds, strict=True)
        )

    def wait_done(self, timeout: float, cancel: threading.Event | None = None) -> bool:
        """Poll until the hand is done (True), the timeout passes or `cancel` is set (False)."""
        deadline = time.monotonic() + timeout
        time.sleep(0.02)
        while time.monotonic() < deadline:
            if cancel is not None and cancel.is_set():
                return False
            try:
                if self.done():
                    return True
            except CanLinkError as exc:  # a lost reply: ask again
                log.debug("hand done poll: %s", exc)
            time.sleep(0.02)
        return False
