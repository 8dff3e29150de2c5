"""Bus and HTTP benchmarks: a 100k-point cloud between two processes through the router
(latency p50/p99, throughput), and POST /grasp latency under 50 concurrent clients.

    python bench/bus.py [--clouds 200] [--clients 50] [--requests 20]

Targets (issue "Foundation"): cloud p50 <= 2 ms, >= 200 MB/s; POST /grasp p99 <= 20 ms.
POST /grasp runs twice: clients back to back (the server's saturation), then each client paced
at --rate requests/s (an open load, the latency a client sees when the server is not saturated).
One-way latency is receive-and-decode time minus the sender's perf_counter stamp (one clock:
both processes are on this host).
"""

from __future__ import annotations

import argparse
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


def http_bench(config: BusConfig, clients: int, per_client: int, rate: float) -> dict[str, float]:
    """POST /grasp from `clients` threads: back to back, then each at `rate` requests/s."""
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
            rows = {}
            for label, r in (("back to back", 0.0), (f"{rate:g}/s each", rate)):
                rows.update(_post_load(url, token, clients, per_client, r, label))
            return rows
        finally:
            api.terminate()
            api.wait(timeout=10)


def _post_load(
    url: str, token: str, clients: int, per_client: int, rate: float, label: str
) -> dict[str, float]:
    headers = {"Authorization": f"Bearer {token}"}
    latencies: list[float] = []
    codes: list[int] = []
    lock = threading.Lock()
    barrier = threading.Barrier(clients)
    rng = np.random.default_rng(0)
    offsets = rng.uniform(0, 1 / rate, clients) if rate else np.zeros(clients)

    def client(offset: float) -> None:
        with httpx.Client(base_url=url, headers=headers) as c:
            c.get("/livez")  # open the connection before timing
            barrier.wait()
            start = time.perf_counter() + offset
            for i in range(per_client):
                if rate:
                    time.sleep(max(0.0, start + i / rate - time.perf_counter()))
                t0 = time.perf_counter()
                r = c.post("/grasp")
                dt = time.perf_counter() - t0
                with lock:
                    latencies.append(dt)
                    codes.append(r.status_code)

    threads = [threading.Thread(target=client, args=(o,)) for o in offsets]
    t0 = time.perf_counter()
    for t in threads:
        t.start()
    for t in threads:
        t.join()
    span = time.perf_counter() - t0
    lat = np.array(latencies) * 1e3
    name = f"POST /grasp x{clients} {label}"
    return {
        f"{name}: p50 ms": float(np.percentile(lat, 50)),
        f"{name}: p99 ms": float(np.percentile(lat, 99)),
        f"{name}: requests/s": len(lat) / span,
        f"{name}: non-202": sum(c != 202 for c in codes),
    }


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    parser.add_argument("--clouds", type=int, default=200)
    parser.add_argument("--clients", type=int, default=50)
    parser.add_argument("--requests", type=int, default=20, help="per client")
    parser.add_argument("--rate", type=float, default=2.0, help="requests/s per client (paced)")
    args = parser.parse_args()
    config = BusConfig(endpoint=f"tcp/127.0.0.1:{free_port()}")
    ctx = mp.get_context("spawn")
    stop = ctx.Event()
    router = ctx.Process(target=router_main, args=(config, stop))
    router.start()
    time.sleep(1.0)
    try:
        rows = {
            **cloud_bench(config, args.clouds),
            **http_bench(config, args.clients, args.requests, args.rate),
        }
    finally:
        stop.set()
        router.join(timeout=5)
        if router.is_alive():
            router.kill()
    print(f"{'measure':<44}{'value':>10}")
    for name, value in rows.items():
        print(f"{name:<44}{value:>10.2f}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
