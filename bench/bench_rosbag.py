"""ROS 2 bags (#27): export and import of a 100-probe log against reading it, the round trip, and the labels found
without the prober's events, all in one run.

    .venv/bin/python bench/bench_rosbag.py [--log LOG.mcap] [--probes 100] [--labels-only]

Without --log it records a blocks session of --probes footholds (the demo's 10x10: 3.3 M messages) first.
Goals: export and import each <= 5x the reader and <= 60 s here, export's peak memory <= 300 MB (whatever the
log's length: it merges per-topic streams); the round trip's labels and DEM equal; with the events stripped and the
slip from each tracking stream (markers, a rigid-body pose, the forces alone), the events' outcome for >= 98% of
the probes and mu_F within 0.01 of the events' for >= 95% (markers, pose), within 0.03 for >= 90% (forces); moving
the tangential start by +-2 ms moves <= 2% of the labels by more than 0.01, by +-5 ms <= 5%.
"""

from __future__ import annotations

import argparse
import json
import math
import subprocess
import sys
import tempfile
from pathlib import Path

import numpy as np
from mcap.reader import make_reader
from mcap.writer import CompressionType, Writer

from analysis.dem import dem_from_log
from analysis.labels import _label, _streams, compare_found, label_log, log_protocol, probe_events
from logformat.messages.probe_pb2 import ProbeEvent, ProbePhase
from logformat.reader import Log
from rig.config import RigConfig, SimConfig
from rig.experiment import parse_footholds, probe_session

LABELLED = ("slipped", "held", "slipped_normal")
REPO = Path(__file__).resolve().parents[1]


def in_child(step: str, source: Path, out: Path | None = None) -> tuple[int, float, float]:
    """(messages, seconds, peak resident MB) of one step alone in a fresh process: the peak is the step's own
    (VmHWM, which starts anew at exec; ru_maxrss would keep the forking parent's)."""
    code = ("import json, sys, time\n"
            "from pathlib import Path\n"
            "sys.path.insert(0, sys.argv[4])\n"
            "step, source, out = sys.argv[1], Path(sys.argv[2]), Path(sys.argv[3])\n"
            "if step == 'read':\n"
            "    from logformat.reader import Log\n"
            "    start, n = time.perf_counter(), 0\n"
            "    with Log.open(source) as log:\n"
            "        for topic in log.topics:\n"
            "            n += sum(1 for _ in log.messages(topic))\n"
            "    t = time.perf_counter() - start\n"
            "elif step == 'export':\n"
            "    from ros.export import export_ros2\n"
            "    r = export_ros2(source, out); n, t = r.messages, r.seconds\n"
            "else:\n"
            "    from ros.bagimport import import_bag\n"
            "    r = import_bag(source, out); n, t = sum(r.written.values()), r.seconds\n"
            "hwm = next(line for line in open('/proc/self/status') if line.startswith('VmHWM'))\n"
            "print(json.dumps([n, t, int(hwm.split()[1]) / 1024]))\n")
    proc = subprocess.run([sys.executable, "-c", code, step, str(source), str(out or ""), str(REPO)],
                          capture_output=True, text=True, check=True)
    n, t, rss = json.loads(proc.stdout.strip().splitlines()[-1])
    return int(n), float(t), float(rss)


def strip_events(src: Path, dst: Path, drop: tuple[str, ...] = ("/probe/events",)) -> None:
    """The log without `drop` (its events, as a lab's recording is): mcap's own reader and writer, records copied."""
    with open(src, "rb") as f, open(dst, "wb") as g:
        reader, writer = make_reader(f), Writer(g, compression=CompressionType.ZSTD)
        writer.start("footprobe", "bench_rosbag")
        summary = reader.get_summary()
        assert summary is not None
        schemas = {sid: writer.register_schema(s.name, s.encoding, s.data) for sid, s in summary.schemas.items()}
        channels = {cid: writer.register_channel(c.topic, c.message_encoding, schemas[c.schema_id], c.metadata)
                    for cid, c in summary.channels.items() if c.topic not in drop}
        for m in reader.iter_metadata():
            writer.add_metadata(m.name, m.metadata)
        for _, channel, msg in reader.iter_messages():
            if channel.id in channels:
                writer.add_message(channels[channel.id], msg.log_time, msg.data, msg.publish_time, msg.sequence)
        writer.finish()


def reference_sensitivity(path: Path, shift_ms: float) -> tuple[int, int]:
    """Event labels that move by more than 0.01 (or change outcome) when the tangential ramp's start moves by
    `shift_ms`: how much the label itself depends on which tracker frame is the slide's reference."""
    with Log.open(path) as log:
        p, probes, s = log_protocol(log), probe_events(log), _streams(log)
    moved = n = 0
    for pid, evs in probes.items():
        base = _label(pid, evs, s, p, 0.03)
        if base.outcome not in LABELLED:
            continue
        n += 1
        shifted = [(t + int(shift_ms * 1e6) if ev.kind == ProbeEvent.PHASE and ev.phase == ProbePhase.TANGENTIAL_RAMP
                    else t, ev) for t, ev in evs]
        lb = _label(pid, shifted, s, p, 0.03)
        moved += lb.outcome != base.outcome or not abs(lb.mu_f - base.mu_f) <= 0.01
    return moved, n


def bag_steps(log: Path, work: Path, la: list) -> None:
    """Export and import, each timed in a process of its own against reading the log, and the round trip."""
    bag, back = work / "bag", work / "back.mcap"
    n, t_read, rss_read = in_child("read", log)
    n_bag, t_export, rss_export = in_child("export", log, bag)
    n_back, t_import, rss_import = in_child("import", bag, back)
    print(f"\n{log}: {n} messages; each step in a process of its own (its peak resident memory)")
    print("| step | s | x reading the log | peak MB | goal |\n| --- | --- | --- | --- | --- |")
    print(f"| footprobe's reader, every message | {t_read:.1f} | 1.00 | {rss_read:.0f} | |")
    for name, count, what, t, rss in (("export", n_bag, "bag", t_export, rss_export),
                                      ("import", n_back, "log", t_import, rss_import)):
        ratio = t / t_read
        met = ratio <= 5 and t <= 60 and (name == "import" or rss <= 300)
        print(f"| {name} ({count} {what} messages) | {t:.1f} | {ratio:.2f} | {rss:.0f} | <= 5x and <= 60 s"
              f"{', <= 300 MB' if name == 'export' else ''}: {'met' if met else 'MISSED'} |")

    lb = label_log(back)[0]
    same = [(a.foothold_id, a.outcome) for a in la] == [(b.foothold_id, b.outcome) for b in lb]
    dmu = max((abs(a.mu_f - b.mu_f) for a, b in zip(la, lb, strict=True) if np.isfinite(a.mu_f)), default=0.0)
    da, db = dem_from_log(log), dem_from_log(back)
    ddem = float(np.nanmax(np.abs(da.heights - db.heights)))
    print(f"\nround trip: outcomes equal {same}, max |d mu_F| {dmu:.3g}, max |d DEM| {ddem:.3g} m, "
          f"NaN cells equal {np.array_equal(np.isnan(da.heights), np.isnan(db.heights))}")


def stream_line(name: str, events: list, found: list, within: float = 0.01, goal_within: float = 95) -> str:
    """How the labels found in the streams with only this tracking match the events': the goals are >= 98% of the
    probes found and with the events' outcome, μ_F within `within` for >= `goal_within`%."""
    check = compare_found(events, found, within)
    n = max(1, check["event_probes"])
    same, close = 100 * check["same_outcome"] / n, 100 * check["within_count"] / max(1, check["labelled_pairs"])
    met = {True: "met", False: "MISSED"}
    return (f"events stripped, slip from {name}: {check['found']} of {check['event_probes']} found "
            f"({100 * check['found'] / n:.1f}%, goal >= 98%: {met[check['found'] >= 0.98 * n]}), "
            f"{check['extra']} extra; same outcome {check['same_outcome']} ({same:.1f}%, goal >= 98%: "
            f"{met[same >= 98]}); mu_F within {within} for {check['within_count']} of {check['labelled_pairs']} "
            f"({close:.1f}%, goal >= {goal_within:g}%: {met[close >= goal_within]}); "
            f"max |d mu_F| {check['max_abs_diff']:.3f}")


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--log", type=Path, help="a footprobe log (default: record a blocks session)")
    ap.add_argument("--probes", type=int, default=100, help="footholds of the recorded session (a square grid)")
    ap.add_argument("--labels-only", action="store_true", help="only the labels from each tracking stream and the "
                    "onset's stability, not the bag's speed and round trip")
    args = ap.parse_args()
    work = Path(tempfile.mkdtemp(prefix="bench_rosbag."))
    log = args.log
    if log is None:
        side = max(1, round(math.sqrt(args.probes)))
        log = work / "blocks.mcap"
        print(f"recording a {side}x{side} blocks session ...", flush=True)
        probe_session(RigConfig(sim=SimConfig(terrain="blocks")), parse_footholds(f"grid:{side}x{side}"), log,
                      scan_frames=10, progress=False)
    la = label_log(log)[0]
    if not args.labels_only:
        bag_steps(log, work, la)
    stripped = work / "no_events.mcap"
    strip_events(log, stripped)
    print()
    print(stream_line("markers", la, label_log(stripped)[0]))
    pose_only = work / "no_events_pose.mcap"
    strip_events(log, pose_only, ("/probe/events", "/tracker/markers"))
    print(stream_line("rigid-body pose (/foot/pose)", la, label_log(pose_only)[0]))
    untracked = work / "no_events_no_tracking.mcap"
    strip_events(log, untracked, ("/probe/events", "/tracker/markers", "/foot/pose"))
    print(stream_line("forces alone", la, label_log(untracked)[0], within=0.03, goal_within=90))
    for shift in (-5.0, -2.0, 2.0, 5.0):
        moved, total = reference_sensitivity(log, shift)
        goal = 2 if abs(shift) <= 2 else 5
        pc = 100 * moved / max(1, total)
        print(f"the event labels themselves, tangential start moved {shift:+.0f} ms: {moved} of {total} move by > 0.01 "
              f"({pc:.1f}%, goal <= {goal}%: {'met' if pc <= goal else 'MISSED'}; 24% at -2 ms on 2026-12-22's main)")
    return 0


if __name__ == "__main__":
    sys.exit(main())
