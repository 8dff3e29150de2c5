"""Bus and HTTP benchmarks: a 100k-point cloud between two processes through the router
(latency p50/p99, throughput), and POST /grasp latency under 50 concurrent clients.

    python bench/bus.py [--clouds 200] [--clients 50] [--requests 20] [--rate 2] [--only http]

Targets (issue "Foundation"): cloud p50 <= 2 ms, >= 200 MB/s; POST /grasp p99 <= 20 ms.
POST /grasp runs twice: clients back to back (the server's saturation: 50 clients each waiting
for its answer see 50 / throughput on average), then each client paced at --rate requests/s (an
open load, the latency a client sees when the server is not saturated). The table also gives
the server's and the clients' CPU time per request (this machine has 2 cores) and the load.
One-way latency is receive-and-decode time minus the sender's perf_counter stamp (one clock:
both processes are on this host).
"""

from __future__ import annotations

import argparse
import asyncio
import multiprocessing as mp
import os
import socket
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path
from typing import Any

import h11
import httpx
import numpy as np

from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.schemas import PointCloud

N_POINTS = 100_000
TOPIC = "bench/cloud"


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def router_main(config: BusConfig, stop: Any) -> None:
    """The router in its own process until `stop` (a multiprocessing Event) is set."""
    from stair_grasp.deploy.router import run_router

    stop_thread = threading.Event()

    def relay() -> None:
        stop.wait()
        stop_thread.set()

    threading.Thread(target=relay, daemon=True).start()
    run_router(config, stop_thread)


def receiver_main(config: BusConfig, expected: int, out: Any, ready: Any) -> None:
    """Subscribe, decode every cloud, report (one-way latencies, bytes, first and last time)."""
    latencies: list[float] = []
    done = threading.Event()
    first: list[float] = []

    def on_cloud(msg: PointCloud) -> None:
        now = time.perf_counter()
        if not first:
            first.append(now)
        latencies.append(now - msg.stamp)
        if len(latencies) >= expected:
            done.set()

    with Bus("bench_rx", config) as bus:
        bus.subscribe(TOPIC, PointCloud, on_cloud, queue_size=1024)
        ready.set()
        done.wait(timeout=120)
        last = time.perf_counter()
    out.put((latencies, first[0] if first else last, last))


def cloud_bench(config: BusConfig, n: int) -> dict[str, float]:
    ctx = mp.get_context("spawn")
    points = np.random.default_rng(0).uniform(-1, 1, (N_POINTS, 3)).astype(np.float32)
    size = points.nbytes
    results = {}
    with Bus("bench_tx", config) as bus:
        pub = bus.publisher(TOPIC, PointCloud, large=True)
        for phase in ("latency", "throughput"):
            out, ready = ctx.Queue(), ctx.Event()
            rx = ctx.Process(target=receiver_main, args=(config, n, out, ready))
            rx.start()
            ready.wait(30)
            time.sleep(0.5)  # let the subscription reach the router
            for seq in range(n):
                pub.put(
                    PointCloud(
                        stamp=time.perf_counter(),
                        seq=seq,
                        sensor="bench",
                        frame_id="base",
                        points=points,
                    )
                )
                if phase == "latency":
                    time.sleep(0.01)  # one cloud in flight at a time
            latencies, t_first, t_last = out.get(timeout=120)
            rx.join()
            lat = np.array(latencies) * 1e3
            if phase == "latency":
                results["cloud p50 ms"] = float(np.percentile(lat, 50))
                results["cloud p99 ms"] = float(np.percentile(lat, 99))
                results["clouds received (latency)"] = len(lat)
            else:
                span = max(t_last - t_first, 1e-9)
                results["cloud throughput MB/s"] = (len(lat) - 1) * size / span / 1e6
                results["clouds received (throughput)"] = len(lat)
    return results


def http_bench(
    config: BusConfig, clients: int, per_client: int, rate: float
) -> list[dict[str, float | str]]:
    """POST /grasp from `clients` connections: back to back, then each at `rate` requests/s."""
    port = free_port()
    with tempfile.TemporaryDirectory() as data:
        env = {**os.environ, **config.env()}
        api = subprocess.Popen(
            [sys.executable, "-m", "stair_grasp.api", "--port", str(port), "--data-dir", data],
            env=env,
            stdout=subprocess.DEVNULL,
            stderr=subprocess.DEVNULL,
        )
        try:
            url = f"http://127.0.0.1:{port}"
            deadline = time.monotonic() + 30
            while True:
                try:
                    if httpx.get(f"{url}/livez").status_code == 200:
                        break
                except httpx.HTTPError:
                    pass
                if time.monotonic() > deadline:
                    raise RuntimeError("the API did not start")
                time.sleep(0.1)
            token = (Path(data) / "token").read_text().strip()
            return [
                _post_load(port, api.pid, token, clients, per_client, r, label)
                for label, r in (("back to back", 0.0), (f"paced {rate:g}/s each", rate))
            ]
        finally:
            api.terminate()
            api.wait(timeout=10)


def _cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (Linux /proc; NaN elsewhere)."""
    try:
        fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except OSError:
        return float("nan")
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


class _Connection:
    """One keep-alive HTTP/1.1 connection (h11 frames it; asyncio moves the bytes)."""

    def __init__(self, reader: asyncio.StreamReader, writer: asyncio.StreamWriter) -> None:
        self._reader, self._writer = reader, writer
        self._h11 = h11.Connection(h11.CLIENT)

    async def exchange(self, request: h11.Request) -> int:
        """Send `request`, read the whole response; its status code."""
        self._writer.write(self._h11.send(request) + self._h11.send(h11.EndOfMessage()))
        status = 0
        while True:
            event = self._h11.next_event()
            if event is h11.NEED_DATA:
                self._h11.receive_data(await self._reader.read(65536))
            elif isinstance(event, h11.Response):
                status = event.status_code
            elif isinstance(event, h11.EndOfMessage):
                self._h11.start_next_cycle()
                return status
            elif isinstance(event, h11.ConnectionClosed):
                raise ConnectionError("the API closed the connection")

    def close(self) -> None:
        self._writer.close()


def _post_load(
    port: int, pid: int, token: str, clients: int, per_client: int, rate: float, label: str
) -> dict[str, float | str]:
    """`clients` connections, each sending `per_client` POST /grasp in turn (at `rate` each, or
    back to back). Latency: from writing the request to reading the whole response.

    The clients are asyncio tasks over h11 (the HTTP/1.1 library httpx and uvicorn use), about
    0.3 ms of CPU per request, so on this 2-core machine they leave the server its core; httpx
    in 50 threads took 2.3 ms, more than the server, and was the bottleneck of its own measure.
    """
    host = f"127.0.0.1:{port}"
    post = h11.Request(
        method="POST",
        target="/grasp",
        headers=[("Host", host), ("Authorization", f"Bearer {token}"), ("Content-Length", "0")],
    )
    livez = h11.Request(method="GET", target="/livez", headers=[("Host", host)])
    rng = np.random.default_rng(0)
    offsets = rng.uniform(0, 1 / rate, clients) if rate else np.zeros(clients)
    latencies: list[float] = []
    late: list[float] = []  # how far behind its schedule each paced request was sent
    codes: list[int] = []

    async def client(conn: _Connection, start: float) -> None:
        for i in range(per_client):
            if rate:
                due = start + i / rate
                await asyncio.sleep(max(0.0, due - time.perf_counter()))
                late.append(time.perf_counter() - due)
            t0 = time.perf_counter()
            codes.append(await conn.exchange(post))
            latencies.append(time.perf_counter() - t0)

    async def run() -> float:
        conns = []
        for _ in range(clients):  # open every connection before timing
            conn = _Connection(*await asyncio.open_connection("127.0.0.1", port))
            await conn.exchange(livez)
            conns.append(conn)
        t0 = time.perf_counter()
        await asyncio.gather(*(client(c, t0 + o) for c, o in zip(conns, offsets, strict=True)))
        span = time.perf_counter() - t0
        for conn in conns:
            conn.close()
        return span

    server0, client0 = _cpu_seconds(pid), time.process_time()
    span = asyncio.run(run())
    server_cpu, client_cpu = _cpu_seconds(pid) - server0, time.process_time() - client0
    lat = np.array(latencies) * 1e3
    n = len(lat)
    return {
        "POST /grasp": f"x{clients} {label}",
        "p50 ms": float(np.percentile(lat, 50)),
        "p99 ms": float(np.percentile(lat, 99)),
        "max ms": float(lat.max()),
        "req/s": n / span,
        "non-202": float(sum(c != 202 for c in codes)),
        "server CPU ms/req": server_cpu / n * 1e3,
        "client CPU ms/req": client_cpu / n * 1e3,
        "sent >5 ms late": float(sum(d > 0.005 for d in late)),
        "load avg": os.getloadavg()[0],
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--clouds", type=int, default=200)
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--requests", type=int, default=20, help="per client")
    parser.add_argument("--rate", type=float, default=2.0, help="requests/s per client (paced)")
    parser.add_argument("--only", choices=("cloud", "http"), help="run one of the two benchmarks")
    args = parser.parse_args()
    config = BusConfig(endpoint=f"tcp/127.0.0.1:{free_port()}")
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    router = ctx.Process(target=router_main, args=(config, stop))
    router.start()
    time.sleep(1.0)
    try:
        clouds = cloud_bench(config, args.clouds) if args.only != "http" else {}
        posts = (
            http_bench(config, args.clients, args.requests, args.rate)
            if args.only != "cloud"
            else []
        )
    finally:
        stop.set()
        router.join(timeout=5)
        if router.is_alive():
            router.kill()
    if clouds:
        print(f"{'measure':<44}{'value':>10}")
        for name, value in clouds.items():
            print(f"{name:<44}{value:>10.2f}")
    if posts:
        print("\nPOST /grasp (target p99 <= 20 ms); CPU time per request from /proc")
        print(f"{'measure':<20}" + "".join(f"{row['POST /grasp']:>26}" for row in posts))
        for key in list(posts[0])[1:]:
            print(f"{key:<20}" + "".join(f"{row[key]:>26.2f}" for row in posts))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
