"""`stair-grasp grasp`, `cancel` and `demo`: the HTTP API from the command line.

Only argparse at import time; the HTTP client is imported when a command runs.
"""

from __future__ import annotations

import argparse
import contextlib
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path
from typing import Any

#: Seconds `demo` waits for a system it started itself to be ready (/readyz 200).
UP_TIMEOUT = 180.0


def _client_args(parser: argparse.ArgumentParser) -> None:
    from stair_grasp.common import runtime

    runtime.add_client_args(parser)


def _connect(args: argparse.Namespace) -> tuple[str, dict[str, str]]:
    from stair_grasp.api.auth import read_token
    from stair_grasp.common import runtime

    token = read_token(runtime.data_dir(args) / "token")
    return runtime.http_url(args), {"Authorization": f"Bearer {token}"}


def _line(job: dict[str, Any]) -> str:
    stage = job["stage"] or "-"
    reason = f": {job['reason']}" if job["reason"] else ""
    return f"{job['id']}  {job['status']:<10} {stage:<9}{reason}"


def cmd_grasp(args: argparse.Namespace) -> int:
    import json

    import httpx

    from stair_grasp.api.errors import SettingsError

    try:
        url, headers = _connect(args)
    except SettingsError as exc:
        print(f"stair-grasp grasp: {exc}", file=sys.stderr)
        return 2
    body = {"after": args.after, "planner": args.planner}
    if args.attempts is not None:
        body["attempts"] = args.attempts
    try:
        r = httpx.post(f"{url}/grasp", headers=headers, json=body, timeout=10)
        if r.status_code != 202:
            print(f"stair-grasp grasp: {r.status_code} {r.text}", file=sys.stderr)
            return 1
        job = r.json()
        print(_line(job), flush=True)
        if args.no_wait:
            return 0
        with httpx.stream("GET", f"{url}{r.headers['location']}/events", timeout=None) as events:
            for raw in events.iter_lines():
                if raw.startswith("data: "):
                    changed = json.loads(raw.removeprefix("data: "))
                    if (changed["status"], changed["stage"]) != (job["status"], job["stage"]):
                        print(_line(changed), flush=True)
                    job = changed
    except httpx.HTTPError as exc:
        print(f"stair-grasp grasp: cannot reach the API at {url}: {exc}", file=sys.stderr)
        return 2
    if job["timings"]:
        print("timings: " + ", ".join(f"{k} {v:.2f} s" for k, v in job["timings"].items()))
    return 0 if job["status"] == "succeeded" else 1


def cmd_cancel(args: argparse.Namespace) -> int:
    import httpx

    from stair_grasp.api.errors import SettingsError

    try:
        url, headers = _connect(args)
        r = httpx.post(f"{url}/grasp/{args.job_id}/cancel", headers=headers, timeout=10)
    except (SettingsError, httpx.HTTPError) as exc:
        print(f"stair-grasp cancel: {exc}", file=sys.stderr)
        return 2
    if r.status_code != 200:
        print(f"stair-grasp cancel: {r.status_code} {r.json().get('detail')}", file=sys.stderr)
        return 1
    print(_line(r.json()))
    return 0


#: The demo's first scene by default: seeds 6-8 hold a bottle, a stapler and a duck. Seeds 0 and
#: 2 hold markers lying flat, which the simulated hand rarely lifts (README, "Where it stands").
DEMO_SEED = 6


def cmd_demo(args: argparse.Namespace) -> int:

    try:
        with instance(args):
            return _demo(args)
    except (RuntimeError, TimeoutError) as exc:
        print(f"stair-grasp demo: {exc}", file=sys.stderr)
        return 2


@contextlib.contextmanager
def instance(args: argparse.Namespace, command: str = "demo") -> Iterator[None]:
    """The running instance of --data-dir, or a simulated one started here and stopped after
    (its log `<command>-up.log` in the data dir)."""
    import httpx

    from stair_grasp.common import runtime

    data_dir = runtime.data_dir(args)
    if runtime.running(data_dir) is not None:
        yield
        return
    cmd = [sys.executable, "-m", "stair_grasp.deploy.cli", "up", "--data-dir", str(data_dir)]
    for flag in ("bus_port", "http_port"):
        if getattr(args, flag, None):
            cmd += [f"--{flag.replace('_', '-')}", str(getattr(args, flag))]
    data_dir.mkdir(parents=True, exist_ok=True)
    log_path = data_dir / f"{command}-up.log"
    print(f"stair-grasp {command}: starting the simulated system (log: {log_path})",
          file=sys.stderr)  # fmt: skip
    with open(log_path, "wb") as log:
        proc = subprocess.Popen(cmd, stdout=log, stderr=subprocess.STDOUT)
    try:
        deadline = time.monotonic() + UP_TIMEOUT
        while True:
            if proc.poll() is not None:
                raise RuntimeError(f"`stair-grasp up` ended with {proc.returncode}; see {log_path}")
            if time.monotonic() > deadline:
                raise TimeoutError(
                    f"the system was not ready in {UP_TIMEOUT:.0f} s; see {log_path}"
                )
            if runtime.running(data_dir) is not None:
                try:
                    if (
                        httpx.get(f"{runtime.http_url(args)}/readyz", timeout=2.0).status_code
                        == 200
                    ):
                        break
                except httpx.HTTPError:
                    pass
            time.sleep(0.5)
        yield
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(timeout=60)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()


def _demo(args: argparse.Namespace) -> int:
    import httpx

    from stair_grasp.api.demo import run_demo, table
    from stair_grasp.api.errors import SettingsError
    from stair_grasp.common import runtime
    from stair_grasp.common.bus import BusError

    pictures = args.pictures or runtime.data_dir(args) / "demo"
    started = time.monotonic()

    def progress(seed: int, job: dict[str, Any]) -> None:
        tries = len(job.get("attempts") or ())
        again = f" (try {tries + 1})" if tries else ""
        why = f": {job['reason']}" if job["reason"] else ""
        print(f"[{time.monotonic() - started:6.1f} s] seed {seed}: {job['status']}, "
              f"{job['stage'] or 'queued'}{again}{why}", flush=True)  # fmt: skip

    try:
        url, headers = _connect(args)
        runs = run_demo(
            runtime.bus_config(args),
            url,
            headers["Authorization"].removeprefix("Bearer "),
            scenes=args.scenes,
            seed=args.seed,
            kind=args.kind,
            after=args.after,
            job_timeout=args.job_timeout,
            on_progress=progress,
            pictures=pictures,
        )
    except (SettingsError, BusError, httpx.HTTPError, TimeoutError) as exc:
        print(f"stair-grasp demo: {exc}", file=sys.stderr)
        return 1
    print(table(runs))
    drawn = [str(run.picture) for run in runs if run.picture is not None]
    if drawn:
        print("the chosen grasps, drawn into the camera's image: " + ", ".join(drawn))
    return 0 if all(run.job["status"] == "succeeded" for run in runs) else 1


def register(subparsers: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add `grasp`, `cancel` and `demo` to the stair-grasp command."""
    g = subparsers.add_parser("grasp", help="start a grasp job and follow it to its end")
    g.add_argument("--after", choices=("place", "hold"), default="place")
    g.add_argument("--planner", choices=("prm", "rrtconnect"), default="prm")
    g.add_argument("--attempts", type=int, help="tries if a grasp misses (default: the API's)")
    g.add_argument("--no-wait", action="store_true", help="print the job and return")
    _client_args(g)
    g.set_defaults(func=cmd_grasp)
    c = subparsers.add_parser("cancel", help="cancel a grasp job")
    c.add_argument("job_id")
    _client_args(c)
    c.set_defaults(func=cmd_cancel)
    d = subparsers.add_parser(
        "demo", help="grasp in fresh simulated scenes (starts `up` when none runs)"
    )
    d.add_argument("--scenes", type=int, default=3)
    d.add_argument(
        "--seed",
        type=int,
        default=DEMO_SEED,
        help=f"first scene's seed ({DEMO_SEED}); seeds 0 and 2 hold markers lying flat",
    )
    d.add_argument("--kind", choices=("single", "clutter"), default="single")
    d.add_argument("--after", choices=("place", "hold"), default="place")
    d.add_argument(
        "--pictures",
        type=Path,
        help="directory for the pictures of the chosen grasps (default: <data dir>/demo)",
    )
    d.add_argument(
        "--job-timeout",
        type=float,
        default=900.0,
        help="seconds a job may take (the simulated world waits for the control loop)",
    )
    _client_args(d)
    d.set_defaults(func=cmd_demo)
