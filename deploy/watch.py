"""The bus seen from outside: a plain Zenoh client session (no liveliness token of its own),
which services are alive, their health, and every message decoded for a person to read."""

from __future__ import annotations

import contextlib
import dataclasses
import queue
import time
from collections.abc import Iterator
from typing import Any

import numpy as np
import zenoh

from stair_grasp.common.bus import BusConfig, zenoh_config
from stair_grasp.schemas import DecodeError, Health, decode, decode_as, keys

SMALL_ARRAY = 8


def open_session(config: BusConfig) -> zenoh.Session:
    """A client session to the instance's router (close it when done)."""
    return zenoh.open(zenoh_config(config))


def alive(session: zenoh.Session, robot: str, timeout: float = 1.0) -> set[str]:
    """The services whose liveliness tokens are on the bus."""
    prefix = keys.key(robot, "alive") + "/"
    replies = session.liveliness().get(keys.alive(robot), timeout=timeout)
    return {str(r.ok.key_expr).removeprefix(prefix) for r in replies if r.ok is not None}


def full_key(robot: str, expr: str) -> str:
    """`arm/state` → `stair/<robot>/arm/state`; expressions starting with `stair/` stay."""
    return expr if expr.startswith("stair/") else f"stair/{robot}/{expr}"


def samples(
    session: zenoh.Session, key_expr: str, duration: float | None, count: int | None
) -> Iterator[tuple[str, str, bytes]]:
    """(key, encoding, payload) of each sample on `key_expr` until `duration` or `count`."""
    inbox: queue.Queue[tuple[str, str, bytes]] = queue.Queue(maxsize=1000)

    def on_sample(s: zenoh.Sample) -> None:
        # a reader slower than the bus loses samples; it never blocks Zenoh
        with contextlib.suppress(queue.Full):
            inbox.put_nowait((str(s.key_expr), str(s.encoding), s.payload.to_bytes()))

    sub = session.declare_subscriber(key_expr, on_sample)
    deadline = None if duration is None else time.monotonic() + duration
    seen = 0
    try:
        while count is None or seen < count:
            left = None if deadline is None else deadline - time.monotonic()
            if left is not None and left <= 0:
                return
            try:
                item = inbox.get(timeout=0.2 if left is None else min(0.2, left))
            except queue.Empty:
                continue
            seen += 1
            yield item
    finally:
        sub.undeclare()  # type: ignore[no-untyped-call]


def health(session: zenoh.Session, robot: str, wait: float = 1.2) -> dict[str, Health]:
    """The latest Health each service published within `wait` seconds (they publish at 1 Hz)."""
    out: dict[str, Health] = {}
    for _key, _enc, payload in samples(session, keys.key(robot, "*/health"), wait, None):
        try:
            h = decode_as(payload, Health)
        except DecodeError:
            continue
        out[h.service] = h
    return out


# --- making messages readable -------------------------------------------------------------------


def _value(v: Any) -> str:
    if isinstance(v, np.ndarray):
        head = f"{v.dtype.str}{list(v.shape)}"
        if v.size <= SMALL_ARRAY:
            return f"{head} {np.array2string(v, precision=4, separator=', ')}"
        if v.dtype.kind == "f" and v.size:
            return f"{head} min {v.min():.4g} max {v.max():.4g}"
        return head
    if dataclasses.is_dataclass(v) and not isinstance(v, type):
        return (
            "{"
            + ", ".join(f"{f.name}={_value(getattr(v, f.name))}" for f in dataclasses.fields(v))
            + "}"
        )
    if isinstance(v, list):
        if len(v) > 3:
            return f"[{len(v)} items: {_value(v[0])}, ...]"
        return "[" + ", ".join(_value(x) for x in v) + "]"
    if isinstance(v, dict):
        if len(v) > 6:
            return f"{{{len(v)} entries}}"
        return "{" + ", ".join(f"{k}: {_value(x)}" for k, x in v.items()) + "}"
    if isinstance(v, float):
        return f"{v:.3f}" if abs(v) >= 1e5 else f"{v:.6g}"  # stamps keep their milliseconds
    if isinstance(v, str):
        return repr(v if len(v) <= 60 else v[:57] + "...")
    return repr(v)


def describe(key: str, encoding: str, payload: bytes) -> str:
    """One line: key, schema/version, then each field (arrays by dtype and shape)."""
    try:
        msg = decode(payload)
    except DecodeError as exc:
        return f"{key}  [{encoding or 'no encoding'}, {len(payload)} B]  undecodable: {exc}"
    fields = "  ".join(f"{f.name}={_value(getattr(msg, f.name))}" for f in dataclasses.fields(msg))
    return f"{key}  {msg.SCHEMA}/{msg.VERSION}  {fields}"
