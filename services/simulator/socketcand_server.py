"""A socketcand server (ASCII CAN over TCP) in front of the virtual pucks, on 127.0.0.1.

python-can's `socketcand` interface is the client: the server greets `< hi >`, answers
`< open can0 >` and `< rawmode >` with `< ok >`, takes `< send ID DLC b0 b1 ... >` and pushes
`< frame ID SECONDS.USEC DATA >`. Every frame a client sends reaches the pucks and the other
clients (it is one bus); every puck reply reaches every client in raw mode. A malformed line is
logged and skipped. One thread serves every client with `selectors` and ticks the pucks; it
also runs the pucks' `on_cycle` (the simulator's lockstep physics step) when a host's control
cycle of packed torques is complete, right after the frame that completes it.
"""

from __future__ import annotations

import logging
import selectors
import socket
import threading
import time
from dataclasses import dataclass, field

from stair_grasp.common import barrett as bt
from stair_grasp.common.scheduling import apply_to_this_thread
from stair_grasp.simulator.errors import SimulatorError
from stair_grasp.simulator.pucks import VirtualPucks

log = logging.getLogger(__name__)

#: After `< rawmode >` is answered, python-can reads the `< ok >` with one recv that must hold
#: nothing else, so frames of other clients are not pushed to a new client for this long.
RAW_GRACE = 0.05
_MAX_LINE = 256


class CanServerError(SimulatorError):
    """The socketcand server cannot start (address in use, bad settings)."""


@dataclass
class _Client:
    sock: socket.socket
    name: str
    inbox: bytearray = field(default_factory=bytearray)
    outbox: bytearray = field(default_factory=bytearray)
    opened: bool = False
    raw_since: float | None = None
    writing: bool = False


def parse_send(line: str) -> bt.Frame:
    """`< send 404 1 30 >` -> Frame(0x404, b"\\x30"); FrameError when the line is not a send."""
    parts = line[1:-1].split()
    if len(parts) < 3 or parts[0] != "send":
        raise bt.FrameError(f"not a send command: {line!r}")
    try:
        arbitration_id, dlc = int(parts[1], 16), int(parts[2], 16)
        data = bytes(int(b, 16) for b in parts[3:])
    except ValueError as exc:
        raise bt.FrameError(f"bad number in {line!r}") from exc
    if len(parts[1]) != 3:
        raise bt.FrameError(f"only 11-bit identifiers (3 hex digits) are served: {line!r}")
    if dlc != len(data):
        raise bt.FrameError(f"DLC {dlc} but {len(data)} data bytes in {line!r}")
    return bt.Frame(arbitration_id, data)


def format_frame(frame: bt.Frame, timestamp: float) -> str:
    """`< frame 423 1733000000.000000 800102 >`; no payload: two spaces, as socketcand."""
    return f"< frame {frame.arbitration_id:03X} {timestamp:.6f} {frame.data.hex().upper()} >"


class SocketcandServer:
    """Serves `pucks` to socketcand clients; `start()` binds and runs one background thread,
    scheduled as `scheduling` asks (common/scheduling.py; "" leaves it as it is): its replies,
    and in lockstep the physics, time every control cycle of the host."""

    def __init__(
        self,
        pucks: VirtualPucks,
        host: str = "127.0.0.1",
        port: int = bt.SOCKETCAND_PORT,  # 0: any free port (tests)
        channel: str = "can0",
        tick_period: float = 0.002,
        scheduling: str = "",
    ) -> None:
        self.pucks, self.channel, self.tick_period = pucks, channel, tick_period
        self.scheduling = scheduling
        self._host, self._port = host, port
        self._sel = selectors.DefaultSelector()
        self._listener: socket.socket | None = None
        self._clients: dict[socket.socket, _Client] = {}
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.frames_in = 0
        self.frames_out = 0
        self.malformed = 0

    @property
    def address(self) -> tuple[str, int]:
        if self._listener is None:
            raise CanServerError("the server is not started")
        host, port = self._listener.getsockname()[:2]
        return host, port

    def start(self) -> SocketcandServer:
        try:
            listener = socket.create_server((self._host, self._port), reuse_port=False)
        except OSError as exc:
            raise CanServerError(f"cannot listen on {self._host}:{self._port}: {exc}") from exc
        listener.setblocking(False)
        self._listener = listener
        self._sel.register(listener, selectors.EVENT_READ)
        self._thread = threading.Thread(target=self._run, name="socketcand", daemon=True)
        self._thread.start()
        log.info("socketcand server on %s:%d (channel %s)", *self.address, self.channel)
        return self

    def stop(self) -> None:
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
        for client in list(self._clients.values()):
            self._drop(client)
        if self._listener is not None:
            self._sel.unregister(self._listener)
            self._listener.close()
            self._listener = None
        self._sel.close()

    def __enter__(self) -> SocketcandServer:
        return self.start()

    def __exit__(self, *exc: object) -> None:
        self.stop()

    # --- the loop ------------------------------------------------------------------------------

    def _run(self) -> None:
        apply_to_this_thread(self.scheduling, "socketcand thread")
        next_tick = time.monotonic()
        while not self._stop.is_set():
            timeout = max(0.0, next_tick - time.monotonic())
            for key, events in self._sel.select(timeout):
                if key.fileobj is self._listener:
                    self._accept()
                    continue
                client = self._clients.get(key.fileobj)  # type: ignore[call-overload]
                if client is None:
                    continue
                if events & selectors.EVENT_READ:
                    self._read(client)
                if events & selectors.EVENT_WRITE and client.sock in self._clients:
                    self._flush(client)
            if time.monotonic() >= next_tick:
                next_tick = max(next_tick + self.tick_period, time.monotonic())
                try:
                    self.pucks.tick()
                except Exception:
                    log.exception("virtual pucks failed to tick")

    def _accept(self) -> None:
        assert self._listener is not None
        try:
            sock, peer = self._listener.accept()
        except BlockingIOError:
            return
        sock.setblocking(False)
        sock.setsockopt(socket.IPPROTO_TCP, socket.TCP_NODELAY, 1)
        client = _Client(sock, f"{peer[0]}:{peer[1]}")
        self._clients[sock] = client
        self._sel.register(sock, selectors.EVENT_READ)
        log.info("socketcand client %s connected", client.name)
        self._queue(client, "< hi >")
        self._flush(client)

    def _read(self, client: _Client) -> None:
        try:
            chunk = client.sock.recv(65536)
        except (BlockingIOError, InterruptedError):
            return
        except OSError:
            chunk = b""
        if not chunk:
            self._drop(client)
            return
        client.inbox += chunk
        frames: list[bt.Frame] = []
        while True:
            start, end = client.inbox.find(b"<"), client.inbox.find(b">")
            if end == -1:
                if len(client.inbox) > _MAX_LINE:
                    log.warning(
                        "client %s: discarding %d bytes with no '>'", client.name, len(client.inbox)
                    )
                    self.malformed += 1
                    client.inbox.clear()
                break
            raw = bytes(client.inbox[: end + 1])
            del client.inbox[: end + 1]
            if start == -1 or start > end:
                self._malformed(client, raw.decode("ascii", "replace"))
                continue
            line = raw[start:].decode("ascii", "replace")
            frame = self._command(client, line)
            if frame is not None:
                frames.append(frame)
        if frames:
            self._deliver(client, frames)

    def _command(self, client: _Client, line: str) -> bt.Frame | None:
        words = line[1:-1].split()
        if client.raw_since is not None and words[:1] == ["send"]:
            try:
                return parse_send(line)
            except bt.FrameError as exc:
                self._malformed(client, f"{line} ({exc})")
                return None
        if words[:1] == ["open"] and not client.opened:
            if words[1:] == [self.channel]:
                client.opened = True
                self._queue(client, "< ok >")
            else:
                log.warning(
                    "client %s asked for bus %s; this server has %s",
                    client.name,
                    words[1:],
                    self.channel,
                )
                self._queue(client, "< error could not open bus >")
        elif words == ["rawmode"] and client.opened:
            client.raw_since = time.monotonic()
            self._queue(client, "< ok >")
        elif words == ["echo"]:
            self._queue(client, "< echo >")
        else:
            self._malformed(client, line)
            return None
        self._flush(client)
        return None

    def _deliver(self, sender: _Client, frames: list[bt.Frame]) -> None:
        replies: list[bt.Frame] = []
        for frame in frames:
            self.frames_in += 1
            try:
                replies.extend(self.pucks.handle(frame))
            except Exception:
                log.exception(
                    "virtual pucks failed on frame %03x %s", frame.arbitration_id, frame.data.hex()
                )
        now = time.time()
        echoed = "".join(format_frame(f, now) for f in frames)
        answered = "".join(format_frame(f, now) for f in replies)
        self.frames_out += len(replies)
        mono = time.monotonic()
        for client in list(self._clients.values()):
            if client.raw_since is None or (
                client is not sender and mono - client.raw_since < RAW_GRACE
            ):
                continue
            self._queue(client, answered if client is sender else echoed + answered)
            self._flush(client)

    # --- plumbing ------------------------------------------------------------------------------

    def _malformed(self, client: _Client, line: str) -> None:
        self.malformed += 1
        log.warning("client %s: skipped malformed line %r", client.name, line[:80])

    def _queue(self, client: _Client, text: str) -> None:
        client.outbox += text.encode("ascii")

    def _flush(self, client: _Client) -> None:
        if not client.outbox:
            return
        try:
            sent = client.sock.send(client.outbox)
        except (BlockingIOError, InterruptedError):
            sent = 0
        except OSError:
            self._drop(client)
            return
        del client.outbox[:sent]
        if client.writing != bool(client.outbox):  # watch for writability only while backed up
            client.writing = bool(client.outbox)
            events = selectors.EVENT_READ | (selectors.EVENT_WRITE if client.writing else 0)
            self._sel.modify(client.sock, events)

    def _drop(self, client: _Client) -> None:
        if self._clients.pop(client.sock, None) is None:
            return
        log.info("socketcand client %s disconnected", client.name)
        self._sel.unregister(client.sock)
        client.sock.close()
