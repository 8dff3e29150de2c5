"""Barrett frames over one python-can bus, with request/reply transactions under one lock.

The control loop and the command threads share the bus: each holds `link.lock` for one short
transaction (send, then collect the replies it expects); frames that arrive for nobody (late
replies, the safety module's broadcast, other nodes' traffic) are dropped and counted.
"""

from __future__ import annotations

import logging
import socket
import threading
import time
from collections.abc import Iterable

import can

from stair_grasp.arm_driver.errors import CanLinkError, StoppedError
from stair_grasp.arm_driver.settings import ArmDriverSettings
from stair_grasp.common import barrett as bt

log = logging.getLogger(__name__)


#: How long one attempt to open the bus may take (python-can's socketcand client alone retries
#: a refused connection for 10 s).
OPEN_TIMEOUT = 12.0
#: How often the caller's stop event is looked at while the bus opens (s).
STOP_POLL = 0.05
#: At most one of python-can's repeated socketcand warnings per this many seconds.
QUIET_PERIOD = 2.0


class _RateLimit(logging.Filter):
    """Lets one record of each message kind through per `period` seconds and counts the rest:
    python-can's socketcand client warns on every retry of a refused connection (a busy loop)
    and on every TCP read that ends inside a frame (routine at 500 Hz)."""

    KINDS = ("Failed to connect to server", "Got incomplete message")

    def __init__(self, period: float) -> None:
        super().__init__()
        self.period = period
        self._last: dict[str, float] = {}
        self.suppressed = 0

    def filter(self, record: logging.LogRecord) -> bool:
        message = record.getMessage()
        kind = next((k for k in self.KINDS if message.startswith(k)), None)
        if kind is None:
            return True
        now = time.monotonic()
        if now - self._last.get(kind, float("-inf")) < self.period:
            self.suppressed += 1
            return False
        self._last[kind] = now
        return True


QUIET_SOCKETCAND = _RateLimit(QUIET_PERIOD)
logging.getLogger("can.interfaces.socketcand.socketcand").addFilter(QUIET_SOCKETCAND)


def _open(settings: ArmDriverSettings) -> can.BusABC:
    if settings.can_interface == "socketcand":
        # python-can's socketcand client retries a refused connection in a busy loop for 10 s:
        # find out first whether anything listens, and let the caller retry at its own pace.
        try:
            socket.create_connection((settings.can_host, settings.can_port), timeout=1.0).close()
        except OSError as exc:
            raise CanLinkError(
                f"no socketcand server on {settings.can_host}:{settings.can_port}: {exc}"
            ) from exc
    try:
        return can.Bus(**settings.can_kwargs())
    except (can.CanError, OSError, ValueError, TimeoutError) as exc:
        raise CanLinkError(f"cannot open CAN bus {settings.can_kwargs()}: {exc}") from exc


def open_bus(settings: ArmDriverSettings, stop: threading.Event | None = None) -> can.BusABC:
    """The python-can bus the settings name (socketcand to the simulator, socketcan on a robot).

    It opens on a thread of its own (python-can's clients block, and retry for seconds) while
    the caller watches `stop`: StoppedError as soon as it is set (a bus that opens later is shut
    down), CanLinkError if the bus cannot be opened within OPEN_TIMEOUT."""
    lock = threading.Lock()
    done = threading.Event()
    result: list[can.BusABC | Exception] = []
    abandoned = False

    def attempt() -> None:
        try:
            outcome: can.BusABC | Exception = _open(settings)
        except Exception as exc:  # handed over to the caller
            outcome = exc
        with lock:
            if abandoned:
                if isinstance(outcome, can.BusABC):
                    outcome.shutdown()
                return
            result.append(outcome)
        done.set()

    threading.Thread(target=attempt, name="can-open", daemon=True).start()
    deadline = time.monotonic() + OPEN_TIMEOUT
    while not done.wait(STOP_POLL):
        stopped = stop is not None and stop.is_set()
        if stopped or time.monotonic() > deadline:
            with lock:
                abandoned = True
                late = result[0] if result else None
            if isinstance(late, can.BusABC):
                late.shutdown()  # opened in the meantime
            if stopped:
                raise StoppedError("stopped while opening the CAN bus")
            raise CanLinkError(f"the CAN bus did not open within {OPEN_TIMEOUT:.0f} s")
    outcome = result[0]
    if isinstance(outcome, Exception):
        raise outcome
    return outcome


class CanLink:
    """Sends validated Barrett frames and collects the replies of one transaction at a time."""

    def __init__(self, bus: can.BusABC) -> None:
        self.bus = bus
        self.lock = threading.RLock()
        self.dropped = 0
        self.bad = 0

    def close(self) -> None:
        with self.lock:
            self.bus.shutdown()

    def send(self, frame: bt.Frame) -> None:
        msg = can.Message(
            arbitration_id=frame.arbitration_id, data=frame.data, is_extended_id=False
        )
        try:
            self.bus.send(msg)
        except (can.CanError, OSError) as exc:
            raise CanLinkError(f"cannot send frame {frame.arbitration_id:03x}: {exc}") from exc

    def recv(self, timeout: float) -> bt.Frame | None:
        """The next Barrett frame within `timeout` s; error, extended, remote frames are skipped."""
        deadline = time.perf_counter() + timeout
        while True:
            remaining = deadline - time.perf_counter()
            try:
                msg = self.bus.recv(timeout=max(0.0, remaining))
            except (can.CanError, OSError) as exc:
                raise CanLinkError(f"CAN receive failed: {exc}") from exc
            if msg is None:
                return None
            if msg.is_error_frame or msg.is_extended_id or msg.is_remote_frame:
                self.bad += 1
            elif msg.arbitration_id != bt.SAFETY_BROADCAST_ID:
                try:
                    return bt.Frame(msg.arbitration_id, bytes(msg.data))
                except bt.FrameError:
                    self.bad += 1
            if remaining <= 0:
                return None

    def drain(self) -> None:
        """Drop whatever is waiting (late replies of an earlier transaction)."""
        while self.recv(0.0) is not None:
            self.dropped += 1

    # --- transactions --------------------------------------------------------------------------

    def collect(
        self, group: int, nodes: Iterable[int], timeout: float, prop: int | None = None
    ) -> dict[int, bt.Frame]:
        """Replies to feedback `group` from each of `nodes` (for property replies, of `prop`)."""
        wanted = set(nodes)
        out: dict[int, bt.Frame] = {}
        deadline = time.perf_counter() + timeout
        while wanted - out.keys():
            frame = self.recv(deadline - time.perf_counter())
            if frame is None:
                break
            src = bt.source_of(frame.arbitration_id)
            if (
                bt.destination_of(frame.arbitration_id) != bt.GROUP_FLAG | group
                or src not in wanted
            ):
                self.dropped += 1
                continue
            if prop is not None and (not frame.data or frame.data[0] & bt.PROPERTY_MASK != prop):
                self.dropped += 1
                continue
            out[src] = frame
        return out

    def get_property(self, node: int, prop: int, timeout: float) -> int:
        """GET one property of one puck; CanLinkError when no valid reply comes in time."""
        with self.lock:
            self.drain()
            self.send(bt.get_frame(node, prop))
            replies = self.collect(bt.FEEDBACK_PROPERTY, [node], timeout, prop)
        if node not in replies:
            raise CanLinkError(
                f"puck {node} did not answer GET {prop} within {timeout * 1e3:.0f} ms"
            )
        try:
            return bt.decode_reply(replies[node].data, prop)[1]
        except bt.FrameError as exc:
            raise CanLinkError(f"puck {node}: bad reply to GET {prop}: {exc}") from exc

    def try_get_property(self, node: int, prop: int, timeout: float) -> int | None:
        try:
            return self.get_property(node, prop, timeout)
        except CanLinkError:
            return None

    def group_get(
        self, group: int, prop: int, nodes: Iterable[int], timeout: float
    ) -> dict[int, int]:
        """GET one property from a group (e.g. 0x405); the values of the pucks that answered."""
        wanted = list(nodes)
        with self.lock:
            self.drain()
            self.send(bt.get_frame(group, prop))
            replies = self.collect(bt.FEEDBACK_PROPERTY, wanted, timeout, prop)
        values = {}
        for node, frame in replies.items():
            try:
                values[node] = bt.decode_reply(frame.data, prop)[1]
            except bt.FrameError:
                self.bad += 1
        return values

    def set_property(self, node: int, prop: int, value: int) -> None:
        """SET a property of a puck or (with the 0x400 flag) a group; no reply is expected."""
        with self.lock:
            self.send(bt.set_frame(node, prop, value))

    def positions(
        self, group: int, prop: int, nodes: Iterable[int], timeout: float
    ) -> dict[int, tuple[int, int | None]]:
        """GET P from a group: packed positions (motor, secondary) of the pucks that answered."""
        wanted = list(nodes)
        with self.lock:
            self.drain()
            self.send(bt.get_frame(group, prop))
            replies = self.collect(bt.FEEDBACK_POSITION, wanted, timeout)
        out = {}
        for node, frame in replies.items():
            try:
                out[node] = bt.decode_positions(frame.data)
            except bt.FrameError:
                self.bad += 1
        return out
