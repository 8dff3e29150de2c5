"""How a time-critical thread asks Linux for the CPU: real-time FIFO priority, or a nice value.

A setting of the form "fifo:<1-99>" (SCHED_FIFO, as a robot's host runs libbarrett's loop),
"nice:<-20..19>" (a larger CFS share), or "" (leave the thread as it is). The kernel may refuse
(no CAP_SYS_NICE): the thread then runs as it is, with one warning. The arm driver's control
thread and the simulator's CAN thread (whose replies time every control cycle) use it.
"""

from __future__ import annotations

import logging
import os
import threading

log = logging.getLogger(__name__)

POLICIES = {"fifo": (1, 99), "nice": (-20, 19)}


def parse(spec: str) -> tuple[str, int] | None:
    """("fifo" | "nice", value) from a setting, None for ""; ValueError if malformed."""
    if not spec:
        return None
    policy, _, raw = spec.partition(":")
    if policy not in POLICIES:
        raise ValueError(f"scheduling {spec!r}: policy must be one of {list(POLICIES)}")
    low, high = POLICIES[policy]
    try:
        value = int(raw)
    except ValueError:
        raise ValueError(f"scheduling {spec!r}: {raw!r} is not an integer") from None
    if not low <= value <= high:
        raise ValueError(f"scheduling {spec!r}: {policy} must be in [{low}, {high}]")
    return policy, value


def apply_to_this_thread(spec: str, thread: str = "control thread") -> bool:
    """Give the calling thread (named `thread` in the log) the scheduling `spec` asks for;
    False (and a warning) if refused."""
    parsed = parse(spec)
    if parsed is None:
        return True
    policy, value = parsed
    tid = threading.get_native_id()
    try:
        if policy == "fifo":
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(value))
        else:
            os.setpriority(os.PRIO_PROCESS, tid, value)
    except (OSError, AttributeError) as exc:  # AttributeError: not Linux
        log.warning("%s keeps its scheduling (%s refused: %s)", thread, spec, exc)
        return False
    log.info("%s scheduled %s", thread, spec)
    return True
