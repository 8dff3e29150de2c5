"""Benchmark of perception on simulator frames: per-stage latency, the rate it sustains, and
frame-in to cloud-out latency over the bus (real Zenoh router, encode and decode included).

Frames come from the simulator's cameras (default rig) on a seeded clutter scene, rendered once
(several frames, each with its own noise). Three measurements:
1. stages: every frame new for both sensors (the worst case: SGBM on every cycle), per stage
   with the sensors in turn, in total also with each sensor in its own thread;
2. steady: ToF at 10 Hz and stereo at 5 Hz, so SGBM runs on every second cycle;
3. bus: the service fed over Zenoh at those rates; latency = Scene received - frame sent.

    python bench/perception.py [--cycles 30] [--seconds 10] [--seed 5]
"""

from __future__ import annotations

import os

os.environ.setdefault("MUJOCO_GL", "egl")  # before anything imports mujoco

import argparse
import dataclasses
import logging
import socket
import threading
import time

import mujoco
import numpy as np

from stair_grasp.common.bus import Bus, BusConfig
from stair_grasp.deploy.router import run_router
from stair_grasp.perception.inputs import SensorFrame
from stair_grasp.perception.pipeline import Pipeline
from stair_grasp.perception.service import PerceptionService
from stair_grasp.perception.settings import PerceptionSettings
from stair_grasp.schemas import CameraInfo, DepthImage, Scene, StereoImages, keys
from stair_grasp.simulator import scenes, sensors, textures

TOF_HZ, STEREO_HZ = 10.0, 5.0


def render_frames(seed: int, n: int) -> list[dict[str, SensorFrame]]:
    scene = scenes.clutter_scene(seed)
    spec = scenes.build_spec(scene)
    textures.apply_textures(spec, scene)
    model = spec.compile()
    data = mujoco.MjData(model)
    mujoco.mj_forward(model, data)
    rig = sensors.default_rig(model)
    out, t_tof, t_stereo = [], [], []
    try:
        for i in range(n):
            t0 = time.perf_counter()
            tof = rig.tof.capture(data, stamp=float(i))
            t1 = time.perf_counter()
            stereo = rig.stereo.capture(data, stamp=float(i))
            t2 = time.perf_counter()
            t_tof.append(t1 - t0)
            t_stereo.append(t2 - t1)
            out.append(
                {
                    "tof": SensorFrame("tof", rig.tof.info(float(i)), tof),
                    "stereo": SensorFrame("stereo", rig.stereo.info(float(i)), stereo),
                }
            )
    finally:
        rig.close()
    print(
        f"simulator rendering (for reference): ToF {1e3 * np.median(t_tof[1:]):.1f} ms, "
        f"stereo pair {1e3 * np.median(t_stereo[1:]):.1f} ms per frame"
    )
    return out


def _new(f: SensorFrame) -> SensorFrame:
    """The same frame as a new message (the pipeline computes each new message once)."""
    return dataclasses.replace(f, frame=dataclasses.replace(f.frame))


def row(name: str, values: list[float], cpu: list[float] | None = None) -> str:
    a = 1e3 * np.asarray(values)
    out = f"{name:<16} {np.median(a):8.1f} {np.percentile(a, 90):8.1f} {a.max():8.1f}"
    return out if cpu is None else out + f" {1e3 * np.median(cpu):8.1f}"


HEADER = f"{'stage':<16} {'median':>8} {'p90':>8} {'max':>8} {'cpu med':>8}"


def bench_stages(frames: list[dict[str, SensorFrame]], cycles: int) -> None:
    """Per stage with the sensors in turn (as the service runs), then the total with each
    sensor in its own thread (settings.parallel_sensors)."""
    pipeline = Pipeline(PerceptionSettings(parallel_sensors=False))
    wall: dict[str, list[float]] = {}
    cpu: dict[str, list[float]] = {}
    totals, total_cpu = [], []
    for i in range(cycles + 1):
        fresh = {k: _new(f) for k, f in frames[i % len(frames)].items()}
        t0, c0 = time.perf_counter(), time.process_time()
        _, timings = pipeline.run(fresh, [])
        if i == 0:
            continue  # warm-up
        totals.append(time.perf_counter() - t0)
        total_cpu.append(time.process_time() - c0)
        for k, v in timings.items():
            wall.setdefault(k, []).append(v)
            cpu.setdefault(k, []).append(timings.cpu[k])
    print(f"\n1. both sensors new every cycle ({cycles} cycles), ms (wall; cpu = process CPU)")
    print(HEADER)
    for k, stage_wall in wall.items():
        print(row(k, stage_wall, cpu[k]))
    print(row("total", totals, total_cpu))
    threaded = Pipeline(PerceptionSettings(parallel_sensors=True))
    parallel, parallel_cpu = cycle_times(threaded, frames, cycles)
    print(row("total, threads", parallel, parallel_cpu) + "  (each sensor in its own thread)")
    print(f"rate if every frame pair were new: {1.0 / np.median(totals):.1f} Hz (in turn)")


def cycle_times(
    pipeline: Pipeline, frames: list[dict[str, SensorFrame]], cycles: int
) -> tuple[list[float], list[float]]:
    """Wall and CPU seconds of each cycle with both sensors' frames new (after a warm-up)."""
    wall, cpu = [], []
    for i in range(cycles + 1):
        fresh = {k: _new(f) for k, f in frames[i % len(frames)].items()}
        t0, c0 = time.perf_counter(), time.process_time()
        pipeline.run(fresh, [])
        if i:
            wall.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    return wall, cpu


def bench_steady(frames: list[dict[str, SensorFrame]], cycles: int) -> None:
    pipeline = Pipeline(PerceptionSettings())
    totals, cpu = [], []
    stereo = frames[0]["stereo"]
    for i in range(cycles + 1):
        tof = _new(frames[i % len(frames)]["tof"])
        if i % round(TOF_HZ / STEREO_HZ) == 0:
            stereo = _new(frames[i % len(frames)]["stereo"])
        t0, c0 = time.perf_counter(), time.process_time()
        pipeline.run({"tof": tof, "stereo": stereo}, [])
        if i:
            totals.append(time.perf_counter() - t0)
            cpu.append(time.process_time() - c0)
    mean, mean_cpu = float(np.mean(totals)), float(np.mean(cpu))
    print(f"\n2. ToF {TOF_HZ:.0f} Hz + stereo {STEREO_HZ:.0f} Hz ({cycles} cycles), ms")
    print(HEADER)
    print(row("cycle", totals, cpu))
    print(
        f"mean cycle {1e3 * mean:.1f} ms wall, {1e3 * mean_cpu:.1f} ms CPU: "
        f"sustains {1.0 / mean:.1f} Hz here, {1.0 / mean_cpu:.1f} Hz per free core"
    )


def free_port() -> int:
    with socket.socket() as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def bench_bus(frames: list[dict[str, SensorFrame]], seconds: float) -> None:
    config = BusConfig(robot="bench", endpoint=f"tcp/127.0.0.1:{free_port()}")
    stop_router = threading.Event()
    router = threading.Thread(target=run_router, args=(config, stop_router), daemon=True)
    router.start()
    time.sleep(0.3)
    service = PerceptionService(PerceptionSettings(), config)
    service.listen()
    stop = threading.Event()
    runner = threading.Thread(target=service.run, args=(stop,), daemon=True)
    runner.start()
    sent: dict[float, float] = {}
    latencies: list[float] = []
    arrivals: list[float] = []

    def on_scene(scene: Scene) -> None:
        now = time.perf_counter()
        if scene.stamp in sent:
            latencies.append(now - sent[scene.stamp])
            arrivals.append(now)

    with Bus("simulator", config) as sim_bus, Bus("api", config) as client:
        client.subscribe(keys.PERCEPTION_SCENE, Scene, on_scene, queue_size=64)
        pubs = {
            "tof": sim_bus.publisher(keys.TOF_DEPTH, DepthImage, large=True),
            "stereo": sim_bus.publisher(keys.STEREO_IMAGES, StereoImages, large=True),
        }
        infos = {
            "tof": sim_bus.publisher(keys.TOF_INFO, CameraInfo),
            "stereo": sim_bus.publisher(keys.STEREO_INFO, CameraInfo),
        }
        time.sleep(0.5)
        period = 1.0 / TOF_HZ
        t_end = time.perf_counter() + seconds
        i = 0
        while time.perf_counter() < t_end:
            tick = time.perf_counter()
            stamp = time.time()
            names = ["tof"] + (["stereo"] if i % round(TOF_HZ / STEREO_HZ) == 0 else [])
            for name in names:
                f = frames[i % len(frames)][name]
                infos[name].put(dataclasses.replace(f.info, stamp=stamp))
                sent[stamp] = time.perf_counter()
                pubs[name].put(dataclasses.replace(f.frame, stamp=stamp, seq=i))
            i += 1
            time.sleep(max(0.0, period - (time.perf_counter() - tick)))
        time.sleep(0.5)
    stop.set()
    runner.join(timeout=5)
    service.close()
    stop_router.set()
    router.join(timeout=2)
    lat = latencies[3:]  # after the first scenes (connections, caches)
    rate = (len(arrivals) - 1) / (arrivals[-1] - arrivals[0]) if len(arrivals) > 1 else 0.0
    print(f"\n3. over the bus, frames at ToF {TOF_HZ:.0f} Hz + stereo {STEREO_HZ:.0f} Hz, ms")
    print(f"{'':<16} {'median':>8} {'p90':>8} {'max':>8}")
    if lat:
        print(row("frame->scene", lat))
    print(f"scenes received: {len(arrivals)} in {seconds:.0f} s of frames: {rate:.1f} Hz")


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawTextHelpFormatter)
    p.add_argument("--cycles", type=int, default=30)
    p.add_argument("--seconds", type=float, default=10.0)
    p.add_argument("--seed", type=int, default=5)
    args = p.parse_args()
    logging.basicConfig(level=logging.WARNING)
    load = os.getloadavg()[0]
    print(f"machine: {os.cpu_count()} cores, load average {load:.1f} (wall times grow with it)")
    frames = render_frames(args.seed, 4)
    tof = frames[0]["tof"].frame
    assert isinstance(tof, DepthImage)
    n = int(np.count_nonzero(tof.depth))
    print(f"scene: clutter seed {args.seed}; ToF 176x144 ({n} valid pixels), stereo 640x480")
    bench_stages(frames, args.cycles)
    bench_steady(frames, args.cycles)
    bench_bus(frames, args.seconds)


if __name__ == "__main__":
    main()
