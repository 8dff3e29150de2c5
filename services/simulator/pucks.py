"""Virtual Barrett pucks: WAM pucks 1-7, the safety module (10) and hand pucks 11-14 on one bus.

`VirtualPucks.handle(frame)` takes one frame from the host and returns the frames the pucks answer;
`VirtualPucks.tick()` runs what real pucks do on their own (wake-up, hand moves, safety checks) and
is called every few milliseconds by the socketcand server. The physics is reached only through the
`JointIO` protocol below and `HandIO` (pucks_hand.py, with the hand pucks' move logic); the MuJoCo
world implements both, unit tests use a fake. Every time-based rule of the physics (heartbeat,
TSTOP, the e-stop rule, the simulated operator's Shift-Activate) reads `clock`: the simulator
passes the world's simulated clock. Only the firmware's wake-up reads `boot_clock` (default:
`clock`): booting is no physics, and the host waits for it in wall time.

When packed torques have reached every WAM puck since the last such moment (0x401 then 0x402:
one control cycle of the driver), `on_cycle` is called; the simulator steps its physics one control
period there. The cycle's GET P comes before its torques, so the step delays no position reply.

Behaviour follows shared/reference/barrett-wam.md: pucks boot in RESET (monitor firmware, only
properties 0-7) and wake on SET STAT=2; GET P answers a packed position to group 3; packed torques
count only in MODE 2 and reach the joints through the transmission
(joint torque = J2MPᵀ · (puck torque / IPNM)); the safety module idles every WAM puck on a
velocity or torque fault or when the host's torque frames stop (heartbeat). Bad frames are logged
and ignored.
"""

from __future__ import annotations

import logging
import threading
import time
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from stair_grasp.common import barrett as bt
from stair_grasp.common import barrett_pendant as pendant
from stair_grasp.common.barrett_properties import Prop, property_table
from stair_grasp.common.robot import params
from stair_grasp.simulator.pucks_hand import HandFirmware, HandIO

log = logging.getLogger(__name__)


class JointIO(Protocol):
    """The WAM's joints as the pucks see them. Called from the CAN server thread: be thread-safe."""

    def joint_positions(self) -> np.ndarray:
        """Joint angles, shape (7,), radians."""
        ...

    def joint_velocities(self) -> np.ndarray:
        """Joint velocities, shape (7,), rad/s."""
        ...

    def monitored_speed(self) -> float:
        """Speed (m/s) of the point the safety module watches: 350 mm past the elbow."""
        ...

    def set_joint_torques(self, tau: np.ndarray) -> None:
        """Apply joint torques tau, shape (7,), N m, until the next call; this ends idle."""
        ...

    def set_idle(self, braked: bool) -> None:
        """Stop applying torques (pucks idle); braked: add the damping of shorted motor windings."""
        ...


@dataclass(frozen=True)
class PuckSettings:
    """How the virtual bus is populated and how its pucks behave."""

    wam_vers: int = 200
    safety_vers: int = 197
    hand_vers: int = 200
    with_hand: bool = True
    start_awake: bool = False
    wake_time: float = 0.05  # s a puck stays silent after SET STAT=2 (real pucks: ~1 s)
    zeroed: bool = True  # the safety module's ZERO: the WAM's positions are absolute
    secondary_encoders: bool = False  # WAM pucks answer DLC 6 (motor + joint encoder)
    heartbeat_timeout: float = 0.25  # s without a torque frame in torque mode -> fault
    #: The simulated operator presses Shift-Activate this long after the host's torque frames
    #: start while the safety module is idle and zeroed; None: only `press_activate()` does.
    auto_activate_after: float | None = 0.2
    tl1: int = 4731
    tl2: int = 5204
    vl1: int = 2048  # Q4.12 m/s
    vl2: int = 4096
    estop_after: float = 0.5  # s still above VL2 after a velocity fault -> e-stop
    finger_tstop_ms: int = 50
    spread_tstop_ms: int = 150


_Q412 = 4096.0  # velocity limits are Q4.12 m/s


class VirtualPuck:
    """One puck: a property store behind the table of its ROLE and VERS, and the wake-up state."""

    def __init__(self, node: int, role: int, vers: int, groups: tuple[int, int, int]) -> None:
        self.node = node
        self.table: Mapping[Prop, int] = property_table(role, vers)
        self._by_id = {v: k for k, v in self.table.items()}
        self.values: dict[Prop, int] = {p: 0 for p in self.table}
        self.values.update({Prop.VERS: vers, Prop.ROLE: role, Prop.SN: 4000 + node, Prop.ID: node})
        self.values.update(dict(zip((Prop.GRPA, Prop.GRPB, Prop.GRPC), groups, strict=True)))
        self.wake_at: float | None = None

    @property
    def awake(self) -> bool:
        return self.values[Prop.STAT] == bt.Status.READY

    def in_group(self, group: int) -> bool:
        return group in (self.values[Prop.GRPA], self.values[Prop.GRPB], self.values[Prop.GRPC])

    def prop_of(self, prop_id: int) -> Prop | None:
        """The property behind an id; a sleeping puck (monitor firmware) knows only ids 0-7."""
        prop = self._by_id.get(prop_id)
        return prop if self.awake or prop_id <= 7 else None

    def read(self, prop: Prop, now: float) -> int:
        return self.values[prop]

    def write(self, prop: Prop, value: int, now: float) -> None:
        if prop in (Prop.VERS, Prop.ROLE, Prop.SN, Prop.ID):
            return
        if prop is Prop.STAT:
            if value == bt.Status.READY and not self.awake and self.wake_at is None:
                self.wake_at = now
            return
        self.values[prop] = value

    def silent(self, now: float, wake_time: float) -> bool:
        """True while waking (transceiver off); turns READY once the wake time has passed."""
        if self.wake_at is None:
            return False
        if now - self.wake_at < wake_time:
            return True
        self.wake_at = None
        self.values[Prop.STAT] = int(bt.Status.READY)
        return False


class WamPuck(VirtualPuck):
    """A WAM motor puck: position in motor counts, MODE, and the torque it was last sent."""

    def __init__(self, node: int, vers: int, settings: PuckSettings) -> None:
        index = node - 1
        super().__init__(node, bt.Role.MOTOR, vers, (0, 1 if node <= 4 else 2, 4))
        self.index = index
        self.values.update({Prop.CTS: params.CTS, Prop.IPNM: int(params.WAM_IPNM[index])})
        self.values[Prop.PIDX] = index % 4 + 1
        self.values[Prop.MT] = params.PUCK_TORQUE_MAX
        self.offset = 0  # counts added to the true position (SET P redefines it)
        self.torque = 0
        self.secondary = settings.secondary_encoders


class VirtualPucks:
    """Every puck on the simulated bus, answering frames from the host (node 0)."""

    def __init__(
        self,
        joints: JointIO,
        hand: HandIO | None,
        settings: PuckSettings | None = None,
        clock: Callable[[], float] = time.monotonic,
        on_cycle: Callable[[], None] | None = None,
        boot_clock: Callable[[], float] | None = None,
    ) -> None:
        """`on_cycle()` runs after each complete set of packed torques (see the module doc)."""
        self.settings = s = settings or PuckSettings()
        self.joints, self.clock, self.on_cycle = joints, clock, on_cycle
        self.boot_clock = boot_clock or clock
        self.wam = [WamPuck(n, s.wam_vers, s) for n in params.WAM_PUCK_IDS]
        self.safety = VirtualPuck(
            params.SAFETY_MODULE_ID, bt.Role.SAFETY, s.safety_vers, (-1, -1, -1)
        )
        sv = self.safety.values
        sv.update({Prop.MODE: int(bt.SafetyMode.IDLE), Prop.ZERO: int(s.zeroed)})
        sv.update({Prop.TL1: s.tl1, Prop.TL2: s.tl2, Prop.VL1: s.vl1, Prop.VL2: s.vl2, Prop.PWR: 1})
        self.hand_pucks: list[VirtualPuck] = []
        self.hand: HandFirmware | None = None
        if s.with_hand and hand is not None:
            self.hand_pucks = [
                VirtualPuck(n, bt.Role.HAND, s.hand_vers, (0, 5, 5)) for n in params.HAND_PUCK_IDS
            ]
            self.hand = HandFirmware(hand, self.hand_pucks, s.finger_tstop_ms, s.spread_tstop_ms)
        self._hand_index = {p.node: i for i, p in enumerate(self.hand_pucks)}
        self.pucks: list[VirtualPuck] = [*self.wam, self.safety, *self.hand_pucks]
        for p in self.pucks:
            p.values[Prop.STAT] = int(bt.Status.READY if s.start_awake else bt.Status.RESET)
        self.last_torque_frame: float | None = None
        self.heartbeat_since: float | None = None
        self.fault: str | None = None
        self.fault_at: float | None = None
        self.warnings = 0
        self.last_speed = 0.0  # Q4.12 m/s, at the last tick
        self.last_torque = 0  # largest puck torque of the last torque frame
        self.cycles = 0  # complete sets of packed torques (host control cycles)
        self._cycle_torques: set[int] = set()  # WAM pucks given a torque in this cycle
        self._lock = threading.RLock()  # the server thread and the pendant's callers
        joints.set_idle(braked=True)

    # --- the bus -------------------------------------------------------------------------------

    def handle(self, frame: bt.Frame) -> list[bt.Frame]:
        """The frames the pucks answer to one frame; anything malformed is logged and ignored."""
        with self._lock:
            return self._handle(frame)

    def _handle(self, frame: bt.Frame) -> list[bt.Frame]:
        now = self.clock()
        if bt.source_of(frame.arbitration_id) != params.HOST_ID:
            return []  # another node's reply: pucks do not answer each other
        to = bt.destination_of(frame.arbitration_id)
        if bt.is_group(to):
            targets = [p for p in self.pucks if p.in_group(to & bt.NODE_MASK)]
        else:
            targets = [p for p in self.pucks if p.node == to]
        booted = self.boot_clock()
        targets = [p for p in targets if not p.silent(booted, self.settings.wake_time)]
        if not targets:
            return []
        if frame.dlc == 8 and bt.is_group(to):
            self._packed_torques(targets, frame.data, now)
            return []
        try:
            request = bt.decode_request(frame.data)
        except bt.FrameError as exc:
            log.debug("ignored frame %03x: %s", frame.arbitration_id, exc)
            return []
        replies: list[bt.Frame] = []
        snapshot: dict[str, np.ndarray] = {}  # one physics read answers a whole group
        for puck in targets:
            prop = puck.prop_of(request.prop)
            if prop is None:
                log.debug("puck %d has no property %d", puck.node, request.prop)
            elif isinstance(request, bt.GetRequest):
                replies.append(self._reply(puck, prop, now, snapshot))
            else:  # a wake-up (SET STAT) is timed on the boot clock
                self._set(puck, prop, request.value, booted if prop is Prop.STAT else now)
        return replies

    def tick(self) -> None:
        """What pucks do between frames: finish wake-ups, move fingers, watch safety limits."""
        with self._lock:
            booted, now = self.boot_clock(), self.clock()
            for p in self.pucks:
                p.silent(booted, self.settings.wake_time)
            self._watch_safety(now)
            if self.hand is not None and self.hand.moving:
                self.hand.advance(now)

    def press_activate(self) -> bool:
        """The pendant's Shift-Activate: safety module ACTIVE and every WAM puck in torque mode."""
        with self._lock:
            return self._activate()

    def _activate(self) -> bool:
        if (
            self.safety.values[Prop.MODE] == bt.SafetyMode.ESTOP
            or not self.safety.values[Prop.ZERO]
        ):
            return False
        self.safety.values[Prop.MODE] = int(bt.SafetyMode.ACTIVE)
        for p in self.wam:
            p.values[Prop.MODE], p.torque = int(bt.Mode.TORQUE), 0
        self.fault = self.fault_at = None
        self.joints.set_joint_torques(np.zeros(params.N_JOINTS))
        log.info("safety module active: WAM pucks in torque mode")
        return True

    def idle_arm(self, reason: str) -> None:
        """Drop the WAM to idle as a safety fault does; call it before the world moves the arm
        under the pucks (a reset). The simulated operator re-activates `auto_activate_after` later,
        once the driver has seen the drop and follows the arm's new position."""
        with self._lock:
            self._fault(reason, self.clock())

    def reset_estop(self) -> None:
        """The pendant's e-stop release: the safety module goes back to idle."""
        with self._lock:
            if self.safety.values[Prop.MODE] == bt.SafetyMode.ESTOP:
                self.safety.values[Prop.MODE] = int(bt.SafetyMode.IDLE)

    # --- replies -------------------------------------------------------------------------------

    def _reply(
        self, puck: VirtualPuck, prop: Prop, now: float, snapshot: dict[str, np.ndarray]
    ) -> bt.Frame:
        if prop is Prop.P and (isinstance(puck, WamPuck) or puck.node in self._hand_index):
            return self._position_reply(puck, snapshot)
        if prop is Prop.PEN and puck is self.safety:
            return bt.reply_frame(
                puck.node, puck.table[prop], pendant.encode_pendant(self._pendant())
            )
        return bt.reply_frame(puck.node, puck.table[prop], puck.read(prop, now))

    def _pendant(self) -> pendant.PendantState:
        """The pendant's parameter lights: a fault stays lit until the arm is activated again."""
        sv = self.safety.values
        levels = {
            "velocity": "warning" if self.last_speed > sv[Prop.VL1] else "safe",
            "torque": "warning" if self.last_torque > sv[Prop.TL1] else "safe",
        }
        if self.fault is not None:
            kind = self.fault.split()[0]
            levels[kind if kind in pendant.PENDANT_PARAMETERS else "other"] = "fault"
        mode = sv[Prop.MODE]
        return pendant.PendantState(
            levels=levels,
            activate_light=mode == bt.SafetyMode.ACTIVE,
            idle_light=mode == bt.SafetyMode.IDLE,
        )

    def _position_reply(self, puck: VirtualPuck, snapshot: dict[str, np.ndarray]) -> bt.Frame:
        if not isinstance(puck, WamPuck):
            assert self.hand is not None
            if "hand" not in snapshot:
                snapshot["hand"] = self.hand.hand.finger_positions()
            counts = self.hand.position_counts(self._hand_index[puck.node], snapshot["hand"])
            return bt.position_frame(puck.node, counts)
        if "q" not in snapshot:
            snapshot["q"] = self.joints.joint_positions()
            snapshot["motor"] = self._motor_counts(snapshot["q"])
        motor = int(snapshot["motor"][puck.index]) + puck.offset
        joint = None
        if puck.secondary:
            joint = _wrap22(round(float(snapshot["q"][puck.index]) * params.CTS / (2 * np.pi)))
        return bt.position_frame(puck.node, _wrap22(motor), joint)

    def _motor_counts(self, q: np.ndarray | None = None) -> np.ndarray:
        """Motor encoder counts (7,) of joint angles q (default: the arm's now), no offsets."""
        motor_rad = params.WAM_J2MP @ (self.joints.joint_positions() if q is None else q)
        counts: np.ndarray = np.round(motor_rad * params.CTS / (2 * np.pi)).astype(int)
        return counts

    # --- SET -----------------------------------------------------------------------------------

    def _set(self, puck: VirtualPuck, prop: Prop, value: int, now: float) -> None:
        if puck is self.safety:
            self._set_safety(prop, value, now)
        elif isinstance(puck, WamPuck):
            self._set_wam(puck, prop, value, now)
        elif self.hand is not None and puck.node in self._hand_index:
            self.hand.set(self._hand_index[puck.node], prop, value, now)

    def _set_safety(self, prop: Prop, value: int, now: float) -> None:
        sv = self.safety.values
        if prop is Prop.MODE:
            if value < sv[Prop.MODE]:  # the host may only move it down
                self._drop_wam(bt.SafetyMode(max(0, value)), "host set safety MODE")
            return
        self.safety.write(prop, value, now)

    def _set_wam(self, puck: WamPuck, prop: Prop, value: int, now: float) -> None:
        if prop is Prop.P:
            puck.offset = value - int(self._motor_counts()[puck.index])
        elif prop is Prop.MODE:
            if value == bt.Mode.TORQUE and self.safety.values[Prop.MODE] != bt.SafetyMode.ACTIVE:
                return  # only the safety module (the pendant) enables torque
            puck.values[Prop.MODE] = int(value)
            if value != bt.Mode.TORQUE and all(
                p.values[Prop.MODE] != bt.Mode.TORQUE for p in self.wam
            ):
                self.joints.set_idle(braked=True)
        elif prop is Prop.T:
            self._apply_torques({puck.index: value}, now)
        else:
            puck.write(prop, value, now)

    # --- torques and safety --------------------------------------------------------------------

    def _packed_torques(self, targets: list[VirtualPuck], data: bytes, now: float) -> None:
        try:
            prop_id, values = bt.decode_packed_torques(data)
        except bt.FrameError as exc:
            log.debug("ignored packed torques: %s", exc)
            return
        by_slot = {}
        for p in targets:
            if isinstance(p, WamPuck) and p.table[Prop.T] == prop_id:
                by_slot[p.index] = values[p.values[Prop.PIDX] - 1]
        if not by_slot:
            return
        self._apply_torques(by_slot, now)
        self._cycle_torques.update(by_slot)
        if len(self._cycle_torques) == len(self.wam):  # every WAM puck has its torque: a cycle
            self._cycle_torques.clear()
            self.cycles += 1
            if self.on_cycle is not None:
                self.on_cycle()

    def _apply_torques(self, by_index: dict[int, int], now: float) -> None:
        if (
            self.last_torque_frame is None
            or now - self.last_torque_frame > self.settings.heartbeat_timeout
        ):
            self.heartbeat_since = now
        self.last_torque_frame = now
        self.last_torque = max(abs(v) for v in by_index.values())
        if self.last_torque > self.safety.values[Prop.TL2]:
            self._fault("torque fault", now)
            return
        for i, v in by_index.items():
            self.wam[i].torque = v
        if self.safety.values[Prop.MODE] != bt.SafetyMode.ACTIVE:
            return
        puck = np.array(
            [p.torque if p.values[Prop.MODE] == bt.Mode.TORQUE else 0 for p in self.wam]
        )
        self.joints.set_joint_torques(params.WAM_J2MP.T @ (puck / params.WAM_IPNM))

    def _watch_safety(self, now: float) -> None:
        s, sv = self.settings, self.safety.values
        mode = sv[Prop.MODE]
        speed_q412 = self.last_speed = self.joints.monitored_speed() * _Q412
        if mode == bt.SafetyMode.ACTIVE:
            stale = (
                self.last_torque_frame is None or now - self.last_torque_frame > s.heartbeat_timeout
            )
            if stale:
                self._fault("heartbeat fault", now)
            elif speed_q412 > sv[Prop.VL2]:
                if sv[Prop.IFAULT] > 0:
                    sv[Prop.IFAULT] -= 1
                else:
                    self._fault("velocity fault", now)
            elif speed_q412 > sv[Prop.VL1]:
                self.warnings += 1
        elif mode == bt.SafetyMode.IDLE:
            too_fast = speed_q412 > sv[Prop.VL2] and self.fault == "velocity fault"
            if too_fast and self.fault_at is not None and now - self.fault_at >= s.estop_after:
                self._drop_wam(bt.SafetyMode.ESTOP, "still too fast after a velocity fault")
            self._maybe_auto_activate(now)

    def _maybe_auto_activate(self, now: float) -> None:
        delay = self.settings.auto_activate_after
        fresh = (
            self.last_torque_frame is not None
            and now - self.last_torque_frame <= self.settings.heartbeat_timeout
        )
        if delay is not None and fresh and self.heartbeat_since is not None:
            waited_fault = self.fault_at is None or now - self.fault_at >= delay
            if now - self.heartbeat_since >= delay and waited_fault:
                self._activate()

    def _fault(self, reason: str, now: float) -> None:
        log.warning("safety module: %s, WAM pucks to idle", reason)
        self._drop_wam(bt.SafetyMode.IDLE, reason)
        self.fault, self.fault_at = reason, now

    def _drop_wam(self, mode: bt.SafetyMode, reason: str) -> None:
        self.safety.values[Prop.MODE] = int(mode)
        for p in self.wam:
            p.values[Prop.MODE], p.torque = int(bt.Mode.IDLE), 0
        self.joints.set_idle(braked=True)
        if mode == bt.SafetyMode.ESTOP:
            log.warning("safety module: e-stop (%s)", reason)


def _wrap22(counts: int) -> int:
    """A position counter keeps its low 22 bits, two's complement (it wraps like the puck's)."""
    raw = int(counts) & 0x3FFFFF
    return raw - (1 << 22) if raw & (1 << 21) else raw
