"""Bench (not a test): the node pipeline fed with a 640x480 bag, as separate processes and as one.

    .venv/bin/python bench/bench_nodes.py [--bag bags/labels_still.mcap] [--rate 30] [--frames 60]
        [--rates 2,4,6,8,10,12,15,20,25,30,35,40,45,50] [--step-frames 30] [--rss-duration 10] [--rss-log FILE]
        [--setups separate,one]

For each set-up (``separate``: model_base, conic_detector,
invariant_descriptor and recognizer as four processes; ``one``: the
``pipeline`` executable) the bench starts the real executables with their
default parameters (and the package's Fast DDS profile,
``invariant_recognition/config/fastdds_profile.xml``, unless
``FASTRTPS_DEFAULT_PROFILES_FILE`` is set; their executor as
``INVARIANT_RECOGNITION_EXECUTOR`` chooses, printed in the first line) in a
private ROS domain, and an in-bench replayer that
publishes the bag's images and camera_infos (restamped with the current
time, looping over the bag) and listens to ``/recognizer/detections``:

1. **Replay at ``--rate``** (default 30 Hz, ``--frames`` images): dropped
   frames (images without a detections message), and latency from the
   replayer's publish of an image to the arrival of the detections with the
   same stamp, p50 / p95 (targets p50 <= 15 ms, p95 <= 30 ms).
2. **Highest rate sustained without drops**: ``--step-frames`` images at each
   rate of ``--rates`` (up to 50 Hz by default, past the camera's 30 Hz, so
   the figure is the pipeline's and not the sweep's limit), stopping at the
   first rate with a drop; the highest rate at which every image got its
   detections, and the CPU time each process spent per image at that rate.
3. **Resident memory** (VmRSS of each process, sampled once a second) over a
   replay of ``--rss-duration`` seconds at the highest sustained rate: first
   and last sample after a warm-up (the first tenth) and the change in
   percent, the range (min, max), the medians of the first and the last
   minute, and the least-squares trend per 10 minutes (the issue asks 10
   minutes flat within +-5 %: ``--rss-duration 600``); ``--rss-log`` keeps
   every sample.

Baseline, measured in this process: ``process_frame`` (the same per-frame
code, no ROS) on the same images; latencies are also printed as a ratio to
its median, the sustained rate as a ratio to its frames per second, and the
CPU time all the processes spend per image in the replay at ``--rate`` as a
ratio to its CPU time per frame (targets: CPU <= 1.3x, no drops, p95
latency <= 2x its median).  That CPU time is also split by thread: the one
that spins the executor (callbacks, wake-ups), the others (the stages'
workers) and Fast DDS's; and, as a dropped frame costs less than a
processed one, it is also given per image that got its detections (with
drops an upper bound of a frame's cost, the figure per image sent a lower
one).
Also measured in this process: ``process_frame`` on each frame after 0.2 s
asleep against the same frame at once after it, the price of waiting
between frames that the nodes pay at low rates.
"""

from __future__ import annotations

import argparse
import os
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from dataclasses import dataclass, field
from pathlib import Path

from _common import ROOT, JsonReport, add_json_option

import numpy as np
import rclpy  # noqa: E402
from diagnostic_msgs.msg import DiagnosticArray  # noqa: E402
from diagnostic_msgs.srv import AddDiagnostics  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.qos import QoSProfile  # noqa: E402
from sensor_msgs.msg import CameraInfo, Image  # noqa: E402
from std_msgs.msg import String  # noqa: E402

from invariant_recognition.threads import limit_blas_threads, limit_opencv_threads  # noqa: E402
from invariant_recognition.frame import process_frame  # noqa: E402
from invariant_recognition.model_file import load_model_file  # noqa: E402
from invariant_recognition.modelbase import ModelBase  # noqa: E402
from invariant_recognition.render import MODEL_BASE_15  # noqa: E402
from invariant_recognition.nodes._node_base import EXECUTOR_VARIABLE, executor_name  # noqa: E402
from invariant_recognition.launcher import dds_environment, pipeline_commands, pipeline_ready  # noqa: E402
from msg_adapters.bag import BagReader  # noqa: E402
from msg_adapters.camera_info import camera_info_to_intrinsics  # noqa: E402
from msg_adapters.image import message_to_gray  # noqa: E402

IMAGE_TOPIC = "/bench/image"
INFO_TOPIC = "/bench/camera_info"


def _commands(setup: str, database: Path) -> dict[str, list[str]]:
    return pipeline_commands(database, IMAGE_TOPIC, INFO_TOPIC, one_process=setup == "one")


def _load_frames(bag: Path) -> list[tuple[Image, CameraInfo]]:
    images, infos = {}, {}
    for message in BagReader(bag).messages():
        msg = message.deserialize()
        stamp = int(msg.header.stamp.sec) * 10**9 + int(msg.header.stamp.nanosec)
        if isinstance(msg, Image):
            images[stamp] = msg
        elif isinstance(msg, CameraInfo):
            infos[stamp] = msg
    frames = [(images[s], infos[s]) for s in sorted(images) if s in infos]
    if not frames:
        raise SystemExit(f"{bag}: no image with a camera_info of the same stamp")
    return frames


def _baseline(frames: list[tuple[Image, CameraInfo]], database: Path) -> tuple[list[float], list[float]]:
    """Seconds per frame of process_frame on the bag's frames (no ROS), wall and CPU (user + system, this
    process), with OpenBLAS as the nodes run it."""
    limit_blas_threads()  # as every executable does at start-up
    limit_opencv_threads()
    times, cpu = [], []
    with ModelBase.open(database) as base:
        for image, info in frames[:3]:  # warm-up: first calls allocate and fill caches
            process_frame(message_to_gray(image), camera_info_to_intrinsics(info), base)
        for image, info in frames:
            grey = message_to_gray(image)
            start, start_cpu = time.perf_counter(), time.process_time()
            process_frame(grey, camera_info_to_intrinsics(info), base)
            times.append(time.perf_counter() - start)
            cpu.append(time.process_time() - start_cpu)
    return times, cpu


def _idle_penalty(frames: list[tuple[Image, CameraInfo]], database: Path, idle_s: float = 0.2) -> tuple[float, float]:
    """Median seconds of process_frame on a frame after ``idle_s`` of sleep, and on the same frame at once after.

    The pairs are adjacent in time, so a slow moment of the machine slows
    both: the ratio is what a process that waits between frames (as the
    nodes do below 50 Hz) pays for waiting.
    """
    idle, warm = [], []
    with ModelBase.open(database) as base:
        for image, info in frames:
            grey, intrinsics = message_to_gray(image), camera_info_to_intrinsics(info)
            for out in (idle, warm):
                if out is idle:
                    time.sleep(idle_s)
                start = time.perf_counter()
                process_frame(grey, intrinsics, base)
                out.append(time.perf_counter() - start)
    return statistics.median(idle), statistics.median(warm)


@dataclass
class _Run:
    published: dict[int, float] = field(default_factory=dict)
    arrived: dict[int, float] = field(default_factory=dict)

    @property
    def dropped(self) -> int:
        return len(set(self.published) - set(self.arrived))

    def latencies_ms(self) -> list[float]:
        return sorted((self.arrived[s] - t) * 1e3 for s, t in self.published.items() if s in self.arrived)


class _Replayer:
    """Publishes frames restamped with the current time and times their detections."""

    def __init__(self) -> None:
        self.context = rclpy.Context()
        rclpy.init(context=self.context)
        self.node = Node("bench_replayer", context=self.context)
        self.image_pub = self.node.create_publisher(Image, IMAGE_TOPIC, QoSProfile(depth=10))
        self.info_pub = self.node.create_publisher(CameraInfo, INFO_TOPIC, QoSProfile(depth=10))
        self.lookup = self.node.create_client(AddDiagnostics, "/model_base/lookup")
        self.run = _Run()
        self._lock = threading.Lock()
        self.node.create_subscription(String, "/recognizer/detections", self._arrived, QoSProfile(depth=100))
        self.drops: dict[str, dict[str, int]] = {}
        self.reasons: dict[str, dict[str, str]] = {}
        self.flows: dict[str, dict[str, str]] = {}
        self.stages: dict[str, dict[str, str]] = {}
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._diagnostics, QoSProfile(depth=100))
        self._executor = SingleThreadedExecutor(context=self.context)
        self._executor.add_node(self.node)
        self._thread = threading.Thread(target=self._executor.spin, daemon=True)
        self._thread.start()

    def _arrived(self, msg: String) -> None:
        now = time.perf_counter()
        # The stamp is at a fixed place of the JSON: parse only what is needed.
        import json

        stamp = json.loads(msg.data)["stamp"]
        with self._lock:
            self.run.arrived[int(stamp["sec"]) * 10**9 + int(stamp["nanosec"])] = now

    def _diagnostics(self, msg: DiagnosticArray) -> None:
        for status in msg.status:
            counts = {kv.key: int(kv.value) for kv in status.values if kv.key.startswith("dropped.")}
            reasons = {kv.key[7:]: kv.value for kv in status.values if kv.key.startswith("reason.")}
            flows = {kv.key: kv.value for kv in status.values if kv.key.startswith(("received.", "published."))}
            stages = {kv.key[:-7]: kv.value for kv in status.values if kv.key.endswith(".p50_ms")}
            with self._lock:
                self.drops[status.name] = counts
                self.reasons[status.name] = reasons
                self.flows[status.name] = flows
                self.stages[status.name] = stages

    def reported(self) -> dict[str, dict[str, dict]]:
        """What the nodes reported on /diagnostics so far, by node: drops (by reason), flows and stage p50s."""
        with self._lock:
            return {"drops": {node: {reason[8:]: n for reason, n in counts.items()}
                              for node, counts in self.drops.items()},
                    "flows": {node: {k: _number(v) for k, v in flows.items()} for node, flows in self.flows.items()},
                    "stage_p50_ms": {node: {k: _number(v) for k, v in stages.items()}
                                     for node, stages in self.stages.items()}}

    def stage_times(self) -> str:
        """Median stage times the nodes reported (their rolling windows), ms."""
        with self._lock:
            return "; ".join(f"{node}: " + ", ".join(f"{k} {v}" for k, v in sorted(stages.items()))
                             for node, stages in sorted(self.stages.items()) if stages)

    def flow_counts(self) -> str:
        """Messages each node reported received and published so far (cumulative)."""
        with self._lock:
            return "; ".join(f"{node}: " + ", ".join(f"{k} {v}" for k, v in sorted(flows.items()))
                             for node, flows in sorted(self.flows.items()) if flows)

    def drop_counts(self) -> str:
        """Drop counters the nodes reported on /diagnostics so far, by node and reason."""
        with self._lock:
            parts = [f"{node} {reason[8:]}={n} (last: {self.reasons.get(node, {}).get(reason[8:], '?')})"
                     for node, counts in sorted(self.drops.items()) for reason, n in sorted(counts.items()) if n]
        return ", ".join(parts) or "none"

    def ready(self, one_process: bool) -> bool:
        return pipeline_ready(self.node, self.lookup, IMAGE_TOPIC, INFO_TOPIC, one_process=one_process)

    def play(self, frames: list[tuple[Image, CameraInfo]], rate_hz: float, count: int, drain_s: float = 3.0) -> _Run:
        with self._lock:
            self.run = _Run()
        period = 1.0 / rate_hz
        start = time.perf_counter()
        for k in range(count):
            image, info = frames[k % len(frames)]
            now_ns = self.node.get_clock().now().nanoseconds
            for msg in (image, info):
                msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(now_ns, 10**9)
            self.info_pub.publish(info)
            t = time.perf_counter()
            self.image_pub.publish(image)
            with self._lock:
                self.run.published[now_ns] = t
            delay = start + (k + 1) * period - time.perf_counter()
            if delay > 0:
                time.sleep(delay)
        end = time.perf_counter() + drain_s
        while time.perf_counter() < end and len(self.run.arrived) < len(self.run.published):
            time.sleep(0.02)
        with self._lock:
            return self.run

    def close(self) -> None:
        self._executor.shutdown()
        self._thread.join(timeout=5)
        self.node.destroy_node()
        rclpy.shutdown(context=self.context)


def _number(text: str) -> int | float | str:
    """A /diagnostics value as the number it holds (the text itself when it is none)."""
    for kind in (int, float):
        try:
            return kind(text)
        except ValueError:
            pass
    return text


def _rss_kib(pid: int) -> int:
    with open(f"/proc/{pid}/status") as f:
        for line in f:
            if line.startswith("VmRSS:"):
                return int(line.split()[1])
    return 0


def _cpu_s(pid: int) -> float:
    """CPU seconds (user + system) process ``pid`` has used so far."""
    with open(f"/proc/{pid}/stat") as f:
        fields = f.read().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")


def _thread_cpu_s(pid: int) -> dict[str, float]:
    """CPU seconds (user + system) of process ``pid``'s threads so far, by kind: ``main`` (the thread that
    spins the executor, so its callbacks and wake-ups), ``dds`` (Fast DDS's threads, named ``dds.*``) and
    ``other`` (the stages' worker threads, a multi-threaded executor's pool)."""
    out = {"main": 0.0, "other": 0.0, "dds": 0.0}
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat") as f:
                text = f.read()
        except OSError:  # the thread ended
            continue
        name, fields = text[text.index("(") + 1:text.rindex(")")], text.rsplit(")", 1)[1].split()
        kind = "main" if int(tid) == pid else "dds" if name.startswith("dds.") else "other"
        out[kind] += (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    return out


def _percentile(values: list[float], q: float) -> float:
    if not values:
        return float("nan")
    rank = (len(values) - 1) * q / 100
    low = int(rank)
    high = min(low + 1, len(values) - 1)
    return values[low] + (values[high] - values[low]) * (rank - low)


def _bench_setup(setup: str, frames, database: Path, args, baseline_ms: float, baseline_cpu_ms: float,
                 env: dict[str, str]) -> dict:
    """Run one set-up and print its figures; returns them."""
    out: dict = {}
    procs = {name: subprocess.Popen(cmd, env=dds_environment(env), cwd=ROOT, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                                    text=True) for name, cmd in _commands(setup, database).items()}
    replayer = _Replayer()
    try:
        end = time.monotonic() + 60
        while not replayer.ready(setup == "one"):
            if time.monotonic() > end or any(p.poll() is not None for p in procs.values()):
                raise SystemExit(f"{setup}: the nodes did not come up")
            time.sleep(0.1)
        replayer.play(frames, 2.0, 4)  # warm-up: imports, first allocations, discovery of the detections publisher
        cpu_before = {name: _cpu_s(proc.pid) for name, proc in procs.items()}
        threads_before = {name: _thread_cpu_s(proc.pid) for name, proc in procs.items()}
        run = replayer.play(frames, args.rate, args.frames)
        run_cpu = {name: (_cpu_s(proc.pid) - cpu_before[name]) * 1e3 / max(1, len(run.published))
                   for name, proc in procs.items()}
        run_threads = {name: {kind: (s - threads_before[name].get(kind, 0.0)) * 1e3 / max(1, len(run.published))
                              for kind, s in _thread_cpu_s(proc.pid).items()} for name, proc in procs.items()}
        lat = run.latencies_ms()
        p50, p95 = _percentile(lat, 50), _percentile(lat, 95)
        print(f"[{setup}] replay at {args.rate:g} Hz, {len(run.published)} images: dropped {run.dropped} "
              f"({100 * run.dropped / max(1, len(run.published)):.0f} %); latency p50 {p50:.1f} ms, p95 {p95:.1f} ms "
              f"(targets 15 / 30 ms; {p50 / baseline_ms:.2f}x / {p95 / baseline_ms:.2f}x the baseline "
              f"{baseline_ms:.1f} ms)")
        total_cpu = sum(run_cpu.values())
        out["replay"] = {"rate_hz": args.rate, "images": len(run.published), "dropped": run.dropped,
                         "latency_p50_ms": p50, "latency_p95_ms": p95, "latency_p50_x_baseline": p50 / baseline_ms,
                         "latency_p95_x_baseline": p95 / baseline_ms, "cpu_ms_per_image": run_cpu,
                         "cpu_total_ms": total_cpu, "cpu_x_baseline": total_cpu / baseline_cpu_ms}
        out["steps"] = []
        print(f"[{setup}] CPU per image at {args.rate:g} Hz (user + system, all threads, drain included): "
              + ", ".join(f"{name} {ms:.1f} ms" for name, ms in run_cpu.items())
              + f"; total {total_cpu:.1f} ms = {total_cpu / baseline_cpu_ms:.2f}x process_frame's "
              f"{baseline_cpu_ms:.1f} ms (target <= 1.3x)")
        out["replay"]["cpu_ms_per_image_by_thread"] = run_threads
        print(f"[{setup}] of which per thread (ms per image; main: spins the executor, other: workers and pools, "
              "dds: Fast DDS): " + "; ".join(f"{name} " + ", ".join(f"{kind} {ms:.1f}" for kind, ms in kinds.items())
                                              for name, kinds in run_threads.items()))
        # A dropped frame costs less than a processed one, so with drops the figure per image sent
        # understates the cost of a frame, and the same CPU per image that got its detections, which
        # also counts what the dropped ones cost, overstates it: the two bound it.
        done = max(1, len(run.published) - run.dropped)
        per_done = total_cpu * len(run.published) / done
        out["replay"]["cpu_total_ms_per_detected_image"] = per_done
        print(f"[{setup}] CPU per image that got its detections ({done} of {len(run.published)}; with drops an "
              "upper bound, the figure per image sent a lower one): total "
              f"{per_done:.1f} ms = {per_done / baseline_cpu_ms:.2f}x process_frame's; executor threads "
              + ", ".join(f"{name} {kinds['main'] * len(run.published) / done:.1f}" for name, kinds in run_threads.items())
              + " ms")
        print(f"[{setup}] targets at {args.rate:g} Hz: CPU {total_cpu / baseline_cpu_ms:.2f}x (<= 1.3x), "
              f"dropped {run.dropped} (0), p95 latency {p95 / baseline_ms:.2f}x process_frame's median (<= 2x)")
        sustained, sustained_cpu = 0.0, {}
        for rate in sorted(args.rates):
            cpu_before = {name: _cpu_s(proc.pid) for name, proc in procs.items()}
            step = replayer.play(frames, rate, args.step_frames)
            cpu = {name: (_cpu_s(proc.pid) - cpu_before[name]) * 1e3 / max(1, len(step.published))
                   for name, proc in procs.items()}
            ok = step.dropped == 0
            out["steps"].append({"rate_hz": rate, "images": args.step_frames, "dropped": step.dropped,
                                 "latency_p50_ms": _percentile(step.latencies_ms(), 50)})
            print(f"[{setup}]   {rate:5.1f} Hz x {args.step_frames}: dropped {step.dropped}, latency p50 "
                  f"{_percentile(step.latencies_ms(), 50):.1f} ms" + ("" if ok else "  <- drops"))
            if not ok:
                break
            sustained, sustained_cpu = rate, cpu
        if sustained_cpu:
            total = sum(sustained_cpu.values())
            print(f"[{setup}] CPU per image at {sustained:g} Hz (user + system, all threads, drain included): "
                  + ", ".join(f"{name} {ms:.1f} ms" for name, ms in sustained_cpu.items())
                  + f"; total {total:.1f} ms ({total / baseline_ms:.2f}x the baseline)")
            out["sustained_cpu_ms_per_image"] = sustained_cpu
            out["sustained_cpu_total_ms"] = total
            out["sustained_cpu_x_baseline"] = total / baseline_ms
        time.sleep(1.2)  # one more /diagnostics report
        out["reported"] = replayer.reported()
        print(f"[{setup}] drops the nodes counted (cumulative): {replayer.drop_counts()}")
        print(f"[{setup}] messages the nodes counted (cumulative): {replayer.flow_counts()}")
        print(f"[{setup}] stage p50 (ms, last {300} frames per node): {replayer.stage_times()}")
        print(f"[{setup}] highest rate without drops: {sustained:g} Hz "
              f"({sustained * baseline_ms / 1e3:.2f}x the baseline's {1e3 / baseline_ms:.1f} frames/s)")
        out["sustained_hz"] = sustained
        out["sustained_x_baseline"] = sustained * baseline_ms / 1e3
        out["rss"] = {}
        rss_rate = sustained or min(args.rates)
        samples: dict[str, list[int]] = {name: [] for name in procs}
        stop = threading.Event()

        def sample() -> None:
            while not stop.wait(1.0):
                for name, proc in procs.items():
                    samples[name].append(_rss_kib(proc.pid))

        sampler = threading.Thread(target=sample, daemon=True)
        sampler.start()
        replayer.play(frames, rss_rate, max(1, int(args.rss_duration * rss_rate)))
        stop.set()
        sampler.join()
        warm = max(1, len(next(iter(samples.values()))) // 10)
        if args.rss_log:
            with open(args.rss_log, "a") as log:
                for name, values in samples.items():
                    log.writelines(f"{setup},{name},{t},{kib}\n" for t, kib in enumerate(values))
        for name, values in samples.items():
            if len(values) <= warm:
                print(f"[{setup}] rss {name}: too short a replay to sample")
                out["rss"][name] = None
                continue
            first, last = values[warm], values[-1]
            kept = np.array(values[warm:], dtype=float) / 1024
            minute = max(1, min(60, len(kept) // 2))
            early, late = float(np.median(kept[:minute])), float(np.median(kept[-minute:]))
            # A trend needs a minute of samples at least (one a second).
            slope = float(np.polyfit(np.arange(len(kept)), kept, 1)[0]) * 600 if len(kept) >= 60 else float("nan")
            out["rss"][name] = {
                "duration_s": args.rss_duration, "rate_hz": rss_rate, "first_mib": first / 1024, "last_mib": last / 1024,
                "change_percent": 100 * (last - first) / first, "min_mib": float(kept.min()),
                "max_mib": float(kept.max()), "range_percent": float(100 * (kept.max() - kept.min()) / kept[0]),
                "window_s": minute, "early_median_mib": early, "late_median_mib": late,
                "median_change_percent": 100 * (late - early) / early, "trend_mib_per_10min": slope,
                "trend_percent": 100 * slope / early}
            print(f"[{setup}] rss {name}: {first / 1024:.1f} -> {last / 1024:.1f} MiB over {args.rss_duration:g} s "
                  f"at {rss_rate:g} Hz ({100 * (last - first) / first:+.1f} %; min {kept.min():.1f}, "
                  f"max {kept.max():.1f} MiB, {100 * (kept.max() - kept.min()) / kept[0]:.1f} % of the first); "
                  f"median of the first / last {minute} s {early:.1f} / {late:.1f} MiB "
                  f"({100 * (late - early) / early:+.1f} %), "
                  f"trend {slope:+.2f} MiB per 10 min ({100 * slope / early:+.1f} %)")
    finally:
        replayer.close()
        for proc in procs.values():
            proc.send_signal(signal.SIGINT)
        for name, proc in procs.items():
            try:
                proc.wait(timeout=20)
            except subprocess.TimeoutExpired:
                proc.kill()
            if proc.returncode not in (0, None):
                print(f"[{setup}] {name} exited {proc.returncode}: {proc.stderr.read()[-500:]}")
                out.setdefault("exits", {})[name] = proc.returncode
    return out


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    parser.add_argument("--bag", type=Path, default=ROOT / "bags" / "labels_still.mcap", help="640x480 bag to replay")
    parser.add_argument("--rate", type=float, default=30.0, help="replay rate for drops and latency, Hz")
    parser.add_argument("--frames", type=int, default=60, help="images replayed for drops and latency")
    parser.add_argument("--rates", type=lambda s: [float(v) for v in s.split(",")],
                        default=[2, 4, 6, 8, 10, 12, 15, 20, 25, 30, 35, 40, 45, 50],
                        help="rates tried for the highest sustained rate, Hz, comma-separated")
    parser.add_argument("--step-frames", type=int, default=30, help="images per rate step")
    parser.add_argument("--rss-duration", type=float, default=10.0, help="seconds of replay for resident memory")
    parser.add_argument("--rss-log", type=Path, help="append every resident-memory sample (setup,node,second,KiB) "
                        "to this CSV file")
    parser.add_argument("--setups", default="separate,one", help="separate, one, or both (comma-separated)")
    add_json_option(parser)
    args = parser.parse_args(argv)
    report = JsonReport.start(__file__, args)
    # The package's Fast DDS profile (as its launch helpers give it) for the nodes and this replayer.
    env = dds_environment(dict(os.environ, ROS_DOMAIN_ID=str(150 + os.getpid() % 80),
                               ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST"))
    os.environ.update(env)
    frames = _load_frames(args.bag)
    width, height = frames[0][0].width, frames[0][0].height
    with tempfile.TemporaryDirectory(prefix="bench-nodes-") as tmp:
        database = Path(tmp) / "models.sqlite"
        with ModelBase.open(database, writable=True) as base:
            base.add_many([load_model_file(ROOT / "bags" / "models" / f"{n}.yaml") for n in MODEL_BASE_15])
        times, cpu = _baseline(frames, database)
        baseline_ms = statistics.median(times) * 1e3
        baseline_cpu_ms = statistics.mean(cpu) * 1e3
        print(f"bag {args.bag.name}: {len(frames)} frames of {width}x{height}; cpus {os.cpu_count()}; "
              f"executor of the executables: {executor_name()} ({EXECUTOR_VARIABLE})")
        print(f"baseline process_frame (same code, no ROS): median {baseline_ms:.1f} ms, "
              f"p95 {_percentile(sorted(t * 1e3 for t in times), 95):.1f} ms per frame; CPU {baseline_cpu_ms:.1f} ms "
              "per frame (mean)")
        idle, warm = _idle_penalty(frames, database)
        print(f"process_frame after 0.2 s asleep: median {idle * 1e3:.1f} ms, against {warm * 1e3:.1f} ms on the same "
              f"frame at once after it ({idle / warm:.2f}x)")
        results: dict = {
            "bag": args.bag.name, "frames": len(frames), "width": width, "height": height, "executor": executor_name(),
            "baseline": {"median_ms": baseline_ms, "p95_ms": _percentile(sorted(t * 1e3 for t in times), 95),
                         "cpu_ms": baseline_cpu_ms},
            "idle": {"after_sleep_ms": idle * 1e3, "at_once_ms": warm * 1e3, "ratio": idle / warm},
            "setups": {}}
        for setup in args.setups.split(","):
            results["setups"][setup.strip()] = _bench_setup(setup.strip(), frames, database, args, baseline_ms,
                                                            baseline_cpu_ms, env)
    report.write(results)
    return 0


if __name__ == "__main__":
    sys.exit(main())
