"""Recorder and reader against the bare `mcap` and foxglove-sdk writers doing the same work, in the same run.

    .venv/bin/python bench/bench_recorder.py [--quick]

Goals: recorder throughput >= 0.8x the bare writer for small 1 kHz-style messages and for 640x480 16UC1 zstd
depth frames; producer stall p99 <= 0.2 ms while the writer compresses (threaded); and the recorder's cost on
a control loop of ~40 us of work plus the rig's per-tick messages <= 3 us per message, counting its writer's
share of the GIL, against the design before (a pure-Python `mcap` writer on a writer thread).
"""

from __future__ import annotations

import argparse
import tempfile
import threading
import time
from collections import deque
from pathlib import Path

import foxglove
import numpy as np
from mcap.reader import make_reader
from mcap.well_known import MessageEncoding
from mcap.writer import CompressionType, Writer
from mcap_protobuf.schema import register_schema

from contract.pinhole import camera_pose
from logformat import wellknown as wk
from logformat.header import RecorderConfig
from logformat.messages.drive_pb2 import DriveCommands, DriveStates
from logformat.messages.probe_pb2 import ForceCommand
from logformat.messages.wrench_pb2 import Wrench
from logformat.reader import Log
from logformat.writer import Recorder
from rig.samplelog import CAMERA_HEIGHT_M, plane_depth

T0 = 1_700_000_000_000_000_000


def wrench(i: int) -> Wrench:
    msg = Wrench(frame_id="ft_sensor", fx=0.1 * i, fy=0.2, fz=25.0, tx=0.01, ty=0.02, tz=0.03,
                 rdt_sequence=i, ft_sequence=i)
    msg.timestamp.FromNanoseconds(T0 + i * 1_000_000)
    return msg


def bare_write(path: Path, topic: str, msgs: list) -> float:
    """The baseline: mcap's Writer on the calling thread, same serialization and chunking."""
    start = time.perf_counter()
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        w.start()
        channel = w.register_channel(topic, MessageEncoding.Protobuf, register_schema(w, type(msgs[0])))
        for seq, m in enumerate(msgs):
            t = m.timestamp.ToNanoseconds()
            w.add_message(channel, log_time=t, data=m.SerializeToString(), publish_time=time.time_ns(),
                          sequence=seq)
        w.finish()
    return time.perf_counter() - start


def recorder_write(path: Path, topic: str, msgs: list) -> float:
    start = time.perf_counter()
    with Recorder(path, handle_sigterm=False, force=True) as rec:  # the bench's own scratch file, every repeat
        for m in msgs:
            rec.write(topic, m)
    return time.perf_counter() - start


def foxglove_write(path: Path, topic: str, msgs: list) -> float:
    """foxglove-sdk's writer on the calling thread: the Rust framing the recorder uses, without the recorder."""
    from mcap_protobuf.schema import build_file_descriptor_set

    start = time.perf_counter()
    ctx = foxglove.Context()
    cls = type(msgs[0])
    schema = foxglove.Schema(name=cls.DESCRIPTOR.full_name, encoding="protobuf",
                             data=build_file_descriptor_set(message_class=cls).SerializeToString())
    with foxglove.open_mcap(str(path), allow_overwrite=True, context=ctx,
                            writer_options=foxglove.mcap.MCAPWriteOptions(chunk_size=1 << 20, compression_threads=0)):
        log = foxglove.Channel(topic, schema=schema, message_encoding="protobuf", context=ctx).base.log
        for m in msgs:
            log(m.SerializeToString(), m.timestamp.ToNanoseconds(), None)
    return time.perf_counter() - start


def throughput(name: str, topic: str, make: callable, n: int, tmp: Path, repeats: int = 3) -> float:
    bare, fox, ours = [], [], []
    for _ in range(repeats):
        bare.append(bare_write(tmp / "bare.mcap", topic, [make(i) for i in range(n)]))
        fox.append(foxglove_write(tmp / "fox.mcap", topic, [make(i) for i in range(n)]))
        ours.append(recorder_write(tmp / "rec.mcap", topic, [make(i) for i in range(n)]))
    b, f, r = min(bare), min(fox), min(ours)
    ratio = b / r
    print(f"{name}: bare mcap {n / b:,.0f} msg/s, bare foxglove-sdk {n / f:,.0f} msg/s, recorder {n / r:,.0f} msg/s "
          f"-> {ratio:.2f}x mcap's (goal >= 0.8x), {f / r:.2f}x foxglove-sdk's")
    return ratio


class PythonMcapThread:
    """The recorder's design before foxglove-sdk: a queue and a writer thread framing with `mcap` in Python."""

    def __init__(self, path: Path) -> None:
        self.queue: deque = deque()
        self.file = open(path, "wb")  # noqa: SIM115 - closed in close()
        self.writer = Writer(self.file, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        self.writer.start()
        self.channels: dict[str, int] = {}
        self.stop = False
        self.thread = threading.Thread(target=self.run, daemon=True)
        self.thread.start()

    def write(self, topic: str, message: object, t_ns: int) -> None:
        self.queue.append((topic, message, t_ns))

    def run(self) -> None:
        while True:
            try:
                topic, m, t = self.queue.popleft()
            except IndexError:
                if self.stop:
                    return
                time.sleep(0.002)
                continue
            if topic not in self.channels:
                self.channels[topic] = self.writer.register_channel(topic, MessageEncoding.Protobuf,
                                                                    register_schema(self.writer, type(m)))
            self.writer.add_message(self.channels[topic], t, m.SerializeToString(), time.time_ns())

    def close(self) -> None:
        self.stop = True
        self.thread.join()
        self.writer.finish()
        self.file.close()


def _work() -> None:
    """~40 us of the small numpy work a control tick does (kinematics, controller, checks)."""
    a = np.zeros(3)
    for _ in range(90):
        a = a + 1.0


def _tick_messages(i: int, t: int) -> list[tuple[str, object]]:
    out: list[tuple[str, object]] = [
        ("/ft/wrench", Wrench(frame_id="ft_sensor", fx=0.1 * i, fy=0.2, fz=25.0, rdt_sequence=i, ft_sequence=i)),
        ("/probe/force_command", ForceCommand(frame_id="world", probe_id=1, fx=1.0, fy=2.0, fz=-25.0))]
    ids, joints = [1, 2, 3], ["hip_abduction", "hip_flexion", "knee"]
    out.append(("/drives/state", DriveStates(node_id=ids, joint=joints, position=[0.1 * i] * 3, velocity=[0.2] * 3,
                                             torque=[0.3] * 3, current=[0.4] * 3, statusword=[0x1237] * 3,
                                             mode=[10] * 3, error_code=[0] * 3)))
    out.append(("/drives/command", DriveCommands(node_id=ids, joint=joints, target_position=[0.0] * 3,
                                                 target_velocity=[0.0] * 3, target_torque=[0.3] * 3,
                                                 target_current=[0.0] * 3, controlword=[0x0F] * 3, mode=[10] * 3)))
    return out


PER_TICK = len(_tick_messages(0, 0))  # the rig's messages of a tick (wrench, force command, drive state, command)


def loop_cost(tmp: Path, ticks: int) -> None:
    """Per-message cost on a lock-step loop (never sleeping): each writer's time per tick beyond the same loop
    that builds the messages and drops them, divided by its PER_TICK messages; the writer thread's share of the GIL
    is in it. Building a message (~1.5 us) is the producer's cost, printed on its own."""
    def run(write: callable | None) -> float:
        start = time.perf_counter()
        for i in range(ticks):
            _work()
            if write is not None:
                t = T0 + i * 1_000_000
                for topic, m in _tick_messages(i, t):
                    write(topic, m, t)
        return (time.perf_counter() - start) / ticks

    bare = min(run(None) for _ in range(2))
    base = min(run(lambda topic, m, t: None) for _ in range(2))
    results = {}
    old = PythonMcapThread(tmp / "old.mcap")
    results["before: Python mcap writer on a thread"] = run(old.write)
    old.close()
    for name, threaded in (("recorder, threaded", True), ("recorder, inline (what sessions use)", False)):
        with Recorder(tmp / f"loop-{threaded}.mcap", RecorderConfig(threaded=threaded), handle_sigterm=False) as rec:
            results[name] = run(rec.write)
    print(f"control-loop cost per message ({bare * 1e6:.1f} us of work + {PER_TICK} messages per tick; building "
          f"them {(base - bare) / PER_TICK * 1e6:.2f} us each):")
    before = (results["before: Python mcap writer on a thread"] - base) / PER_TICK
    for name, per_tick in results.items():
        per_msg = (per_tick - base) / PER_TICK
        print(f"  {name}: {per_msg * 1e6:.2f} us per message ({before / per_msg:.1f}x cheaper than before)"
              if not name.startswith("before") else f"  {name}: {per_msg * 1e6:.2f} us per message")
    print("  goal: <= 3 us per message")


def stall(tmp: Path, seconds: float) -> None:
    """Duration of each producer call at 1 kHz wrench + 30 Hz depth, paced to the wall clock."""
    depth = plane_depth(camera_pose(CAMERA_HEIGHT_M), rng=np.random.default_rng(0))
    T = camera_pose(CAMERA_HEIGHT_M)

    def session(write: callable) -> np.ndarray:
        calls = []
        start = time.monotonic()
        for i in range(int(seconds * 1000)):
            delay = start + i / 1000 - time.monotonic()
            if delay > 0:
                time.sleep(delay)
            t = time.time_ns()
            msgs = [("/ft/wrench", wrench(i))]
            if i % 33 == 0:
                msgs += [("/tf", wk.frame_transforms(t, [wk.frame_transform(t, "world", "depth_camera", T)])),
                         ("/depth/image", wk.depth_image(t, depth, "depth_camera"))]
            for topic, m in msgs:
                c0 = time.perf_counter_ns()
                write(topic, m, t)
                calls.append(time.perf_counter_ns() - c0)
        return np.asarray(calls) * 1e-6

    with Recorder(tmp / "stall.mcap", RecorderConfig(threaded=True), handle_sigterm=False) as rec:
        ours = session(rec.write)
    with open(tmp / "inline.mcap", "wb") as f:
        w = Writer(f, chunk_size=1 << 20, compression=CompressionType.ZSTD)
        w.start()
        channels: dict[str, int] = {}

        def inline(topic: str, m: object, t: int) -> None:
            if topic not in channels:
                channels[topic] = w.register_channel(topic, MessageEncoding.Protobuf, register_schema(w, type(m)))
            w.add_message(channels[topic], log_time=t, data=m.SerializeToString(), publish_time=t)

        base = session(inline)
        w.finish()
    p_ours, p_base = np.percentile(ours, 99), np.percentile(base, 99)
    print(f"producer stall p99: recorder {p_ours:.3f} ms (max {ours.max():.2f}), inline writer {p_base:.3f} ms "
          f"(max {base.max():.2f}) -> {p_base / p_ours:.0f}x lower (goal p99 <= 0.2 ms)")


def read(tmp: Path) -> None:
    from rig.samplelog import record_sample_session

    path = tmp / "read.mcap"
    record_sample_session(path, seconds=10.0)
    start = time.perf_counter()
    n = 0
    with open(path, "rb") as f:
        for _, _, m in make_reader(f).iter_messages(topics=["/ft/wrench"]):
            Wrench().ParseFromString(m.data)
            n += 1
    bare = time.perf_counter() - start
    with Log.open(path) as log:
        for topic in ("/ft/wrench", "/drives/state", "/tracker/markers"):
            start = time.perf_counter()
            cols = log.series(topic)
            dt = time.perf_counter() - start
            rows = len(cols["t_ns"])
            extra = f" (bare iterate+parse {n / bare:,.0f} msg/s -> {bare / dt * rows / n:.2f}x)" \
                if topic == "/ft/wrench" else ""
            print(f"read {topic}: {rows / dt:,.0f} rows/s into numpy columns{extra}")
        start = time.perf_counter()
        frames = sum(f.depth_m.size > 0 for f in log.depth_frames())
        dt = time.perf_counter() - start
        print(f"read /depth/image: {frames / dt:,.0f} frames/s decoded to metres ({frames * 614400 / dt / 1e6:,.0f} "
              f"MB/s raw)")


def zstd_levels(tmp: Path, ticks: int, repeats: int = 3) -> None:
    """A sim session's rows (the drives' state, one wrench a tick; smooth signals with sensor noise) at zstd level
    1 (the default) and 3 (zstd's own default, the one before): µs per message in the loop, and the file's size."""
    k = np.arange(ticks)[:, None]
    rng = np.random.default_rng(0)
    joints = {"node_id": [1, 2, 3], "joint": ["hip_aa", "hip_fe", "knee_fe"]}
    result = {}
    for level in (3, 1):
        best, size = np.inf, 0
        for r in range(repeats):
            path = tmp / f"zstd{level}-{r}.mcap"
            with Recorder(path, RecorderConfig(compression="zstd", zstd_level=level), handle_sigterm=False) as rec:
                state = rec.rows("/drives/state", DriveStates, joints, 3)
                ft = rec.rows("/ft/wrench", Wrench, {"frame_id": "ft_sensor"})
                floats = np.sin(k * 1e-3 * np.arange(1, len(state.layout.floats) + 1))
                floats += np.round(rng.normal(0, 1e-4, floats.shape), 6)
                ints = np.full((ticks, len(state.layout.ints)), 0x1237)
                forces = 20 * np.sin(k * 1e-3 * np.arange(1, 7)) + rng.normal(0, 0.02, (ticks, 6))
                start = time.perf_counter()
                for i in range(ticks):
                    t = T0 + i * 1_000_000
                    state.append(t, floats[i], ints[i])
                    ft.append(t, forces[i], (0, i, i, 0))
                rec.hand_over_rows()
                best = min(best, (time.perf_counter() - start) / (2 * ticks))
            size = path.stat().st_size
        result[level] = (best, size)
        print(f"zstd level {level}: {1e6 * best:.2f} us per row message in the loop (encode, write, compress), "
              f"{size / 1e6:.1f} MB")
    (t1, s1), (t3, s3) = result[1], result[3]
    print(f"zstd level 1 against 3: {t1 / t3:.2f}x the time per message, {s1 / s3:.3f}x the size")


def main() -> None:
    parser = argparse.ArgumentParser()
    parser.add_argument("--quick", action="store_true")
    args = parser.parse_args()
    scale = 0.2 if args.quick else 1.0
    depth = plane_depth(camera_pose(CAMERA_HEIGHT_M), rng=np.random.default_rng(0))
    with tempfile.TemporaryDirectory() as d:
        tmp = Path(d)
        throughput("small messages (Wrench)", "/ft/wrench", wrench, int(200_000 * scale), tmp)
        throughput("depth frames 640x480 16UC1 zstd", "/depth/image",
                   lambda i: wk.depth_image(T0 + i * 33_000_000, depth, "depth_camera"), int(150 * scale), tmp)
        loop_cost(tmp, int(20_000 * scale))
        zstd_levels(tmp, int(40_000 * scale))
        stall(tmp, seconds=5.0 * scale)
        read(tmp)


if __name__ == "__main__":
    main()
