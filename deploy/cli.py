"""The `stair-grasp` command: up, status, token, watch, router, and each service's commands.

Each service with a `stair_grasp.<svc>.cli` module, and the offline laboratory
(`stair_grasp.lab.cli`: train, eval), adds its subcommands through `register(subparsers)`; a
service that has none is skipped. Client commands find the running instance from --data-dir
(runtime.json); --bus-port/--http-port override it.
"""

from __future__ import annotations

import argparse
import importlib
import sys
from pathlib import Path

from stair_grasp.common import runtime

#: Packages whose `cli.register` adds commands: the services, and the offline laboratory.
SERVICE_CLIS = ("simulator", "perception", "grasp_planner", "api", "lab")


def cmd_up(args: argparse.Namespace) -> int:
    from stair_grasp.common.bus import DEFAULT_BUS_PORT
    from stair_grasp.common.process import stop_event_on_signals
    from stair_grasp.common.runtime import DEFAULT_HTTP_PORT
    from stair_grasp.deploy.launcher import Launcher, LaunchError, LaunchOptions, load_profile

    try:
        profile = load_profile(args.profile)
    except LaunchError as exc:
        print(f"stair-grasp up: {exc}", file=sys.stderr)
        return 2
    options = LaunchOptions(
        profile=profile,
        data_dir=runtime.data_dir(args),
        bus_port=args.bus_port or DEFAULT_BUS_PORT,
        http_port=args.http_port or DEFAULT_HTTP_PORT,
        http_host=args.host,
    )
    launcher = Launcher(options)
    # a second Ctrl-C: no more waiting for services to stop
    return launcher.run(stop_event_on_signals(on_repeat=launcher.hurry.set))


def cmd_router(args: argparse.Namespace) -> int:
    from stair_grasp.common.bus import BusConfig
    from stair_grasp.common.process import configure_service_logging
    from stair_grasp.deploy.router import run_router

    configure_service_logging()
    config = BusConfig.from_env()
    if args.bus_port:
        config = BusConfig(robot=config.robot, endpoint=f"tcp/127.0.0.1:{args.bus_port}")
    run_router(config)
    return 0


def cmd_token(args: argparse.Namespace) -> int:
    from stair_grasp.api.auth import read_token
    from stair_grasp.api.errors import SettingsError

    path = runtime.data_dir(args) / "token"
    try:
        print(read_token(path))
    except SettingsError as exc:
        print(
            f"stair-grasp token: {exc} (has `stair-grasp up` run with this --data-dir?)",
            file=sys.stderr,
        )
        return 1
    return 0


def cmd_status(args: argparse.Namespace) -> int:
    from stair_grasp.deploy import watch

    rt = runtime.client_runtime(args)
    live = runtime.running(runtime.data_dir(args))
    where = f"pid {live.pid}, profile {live.profile}" if live else "no `up` in this data dir"
    print(f"instance: {where}; bus {rt.bus_endpoint}; HTTP {rt.http_url}")
    session = watch.open_session(runtime.bus_config(args))
    try:
        alive = watch.alive(session, rt.robot)
        health = watch.health(session, rt.robot, wait=args.wait)
    finally:
        session.close()  # type: ignore[no-untyped-call]
    names = sorted(set(alive) | set(health) | set(live.services if live else []))
    if not names:
        print("no service on the bus")
        return 1
    for name in names:
        h = health.get(name)
        if name in alive:
            state = h.state if h else "alive"
        else:
            state = "SKIPPED (module missing)" if live and name in live.skipped else "NOT ALIVE"
        print(f"{name:>13}  {state}")
        if h is not None:
            if h.detail:
                print(f"{'':>15}{h.detail}")
            for item in h.missing:
                print(f"{'':>15}missing {item}")
            for key, value in sorted(h.counters.items()):
                print(f"{'':>15}{key} = {value}")
    return 0


def cmd_watch(args: argparse.Namespace) -> int:
    from stair_grasp.deploy import watch

    rt = runtime.client_runtime(args)
    key = watch.full_key(rt.robot, args.keyexpr)
    session = watch.open_session(runtime.bus_config(args))
    print(f"watching {key} on {rt.bus_endpoint} (Ctrl-C stops)", file=sys.stderr)
    try:
        for k, enc, payload in watch.samples(session, key, args.duration, args.count):
            print(watch.describe(k, enc, payload), flush=True)
    except KeyboardInterrupt:
        pass
    finally:
        session.close()  # type: ignore[no-untyped-call]
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(prog="stair-grasp", description=__doc__)
    sub = parser.add_subparsers(dest="command", required=True, metavar="COMMAND")

    up = sub.add_parser("up", help="start the whole system as local processes")
    up.add_argument("--profile", default="sim", help="sim (default), robot, or a .toml path")
    runtime.add_client_args(up)
    up.add_argument("--host", default="127.0.0.1", help="address the HTTP API binds")
    up.set_defaults(func=cmd_up)

    status = sub.add_parser("status", help="which services are alive, and their health")
    runtime.add_client_args(status)
    status.add_argument("--wait", type=float, default=1.5, help="seconds to collect health")
    status.set_defaults(func=cmd_status)

    token = sub.add_parser("token", help="print the HTTP API's bearer token")
    token.add_argument("--data-dir", type=Path, default=None, help="instance directory")
    token.set_defaults(func=cmd_token)

    w = sub.add_parser("watch", help="print each message on a key expression, decoded")
    w.add_argument("keyexpr", help="e.g. arm/state, perception/**, or a full stair/<robot>/...")
    runtime.add_client_args(w)
    w.add_argument("--count", type=int, default=None, help="stop after N messages")
    w.add_argument("--duration", type=float, default=None, help="stop after S seconds")
    w.set_defaults(func=cmd_watch)

    router = sub.add_parser("router", help="run the Zenoh router alone (`up` starts it)")
    router.add_argument("--bus-port", type=int, default=None, help="port to listen on")
    router.set_defaults(func=cmd_router)

    for svc in SERVICE_CLIS:
        _register(svc, sub)
    return parser


def _register(svc: str, sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    """Add `stair_grasp.<svc>.cli`'s commands; a broken one is reported, never fatal."""
    name = f"stair_grasp.{svc}.cli"
    try:
        importlib.import_module(name).register(sub)
    except ModuleNotFoundError as exc:
        if exc.name != name:
            print(f"stair-grasp: {svc} commands unavailable: {exc}", file=sys.stderr)
    except Exception as exc:  # another service's bug must not take up/status/router down
        print(f"stair-grasp: {svc} commands unavailable: {exc!r}", file=sys.stderr)


def main(argv: list[str] | None = None) -> int:
    args = build_parser().parse_args(argv)
    return int(args.func(args) or 0)


if __name__ == "__main__":
    raise SystemExit(main())
