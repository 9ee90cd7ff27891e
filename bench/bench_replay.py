"""The replay at display rate against the full-rate one, on one 100-probe session, in the same run.

    .venv/bin/python bench/bench_replay.py [--log LOG.mcap] [--prediction P.npz] [--repeats 3] [--compare OLD.rrd]

Goals (issue #28, case 21): a 100-probe recording <= 15 MB, and the web viewer's panels all drawn within 15 s
of opening its URL in headless Chromium. "Drawn" is judged from screenshots: the first moment the viewport
(the views, not the header or the side panels) came within 0.5% of its pixels of its final picture and stayed
there. An empty recording is measured too: what the viewer takes to start, whatever the data.
The default log is `logs/bench/blocks.mcap`, the 10x10 `blocks` session `bench/bench_predict.py` also uses
(probed on the first run, ~2 min). `--compare` measures a recording made otherwise beside them (e.g. by an
earlier version of footprobe, of the same log).
"""

from __future__ import annotations

import argparse
import statistics
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))  # the headless Chromium driver the viewer tests use

from analysis.replay import open_viewer, replay  # noqa: E402
from contract.viewer import listening, web_viewer_url  # noqa: E402
from rig.twin import free_tcp_port  # noqa: E402
from tests.chromium import chromium, settle  # noqa: E402

VIEWPORT = (200, 36, 1100, 728)  # the views in FLAGS' 1400x900 window: left of the selection panel
GOAL_MB, GOAL_S = 15.0, 15.0


def session(log: Path) -> Path:
    if not log.exists():
        log.parent.mkdir(parents=True, exist_ok=True)
        subprocess.run([sys.executable, "-m", "footprobe", "probe", "--terrain", "blocks", "--footholds",
                        "grid:10x10", "-o", str(log)], check=True, stdout=subprocess.DEVNULL)
    return log


def empty(path: Path) -> Path:
    import rerun as rr

    rec = rr.RecordingStream("footprobe", recording_id="empty")
    rec.save(path)
    rec.log("/world/origin", rr.Points3D([[0.0, 0.0, 0.0]]))
    rec.flush()
    rec.disconnect()
    return path


def drawn_after(rrd: Path) -> float | None:
    web, grpc = free_tcp_port(), free_tcp_port()
    viewer = open_viewer(rrd, serve=True, web_port=web, grpc_port=grpc)
    try:
        deadline = time.monotonic() + 30
        while not listening("127.0.0.1", web) and time.monotonic() < deadline:
            time.sleep(0.1)
        return settle(web_viewer_url("127.0.0.1", web, grpc), 240, still_s=8).populated_at(VIEWPORT)
    finally:
        viewer.terminate()
        viewer.wait(timeout=30)


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--log", type=Path, default=ROOT / "logs" / "bench" / "blocks.mcap")
    ap.add_argument("--prediction", type=Path, help="a prediction.npz of the log, drawn beside the DEM")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--compare", type=Path, action="append", default=[], help="another .rrd to measure")
    args = ap.parse_args()
    if chromium() is None:
        print("skipped: no chromium (`make browser` installs it)")
        return 0
    log = session(args.log)
    with tempfile.TemporaryDirectory(prefix="footprobe-bench-replay-") as tmp:
        rrds = {"empty recording": empty(Path(tmp) / "empty.rrd")}
        for name, full in (("full rate (--full-rate)", True), ("display rate (default)", False)):
            start = time.perf_counter()
            rrds[name] = replay(log, save=Path(tmp) / f"{'full' if full else 'display'}.rrd",
                                prediction=args.prediction, full_rate=full)
            print(f"{name}: replay {time.perf_counter() - start:.1f} s, {rrds[name].stat().st_size / 1e6:.1f} MB",
                  flush=True)
        rrds |= {f"given: {path.name}": path for path in args.compare}
        sizes = {name: rrd.stat().st_size / 1e6 for name, rrd in rrds.items()}
        times: dict[str, list[float]] = {name: [] for name in rrds}
        for k in range(args.repeats):  # interleaved: the machine's moods fall on every variant alike
            for name, rrd in rrds.items():
                t = drawn_after(rrd)
                times[name].append(float("nan") if t is None else t)
                print(f"  run {k + 1}: {name}: drawn after {t} s", flush=True)
    print(f"\n{log.name}: {'recording':24s} {'MB':>6s} {'drawn after, s (median; runs)':>34s}")
    for name in rrds:
        runs = ", ".join(f"{t:.1f}" for t in times[name])
        print(f"  {name:24s} {sizes[name]:6.1f} {statistics.median(times[name]):8.1f} ({runs})")
    full, display = "full rate (--full-rate)", "display rate (default)"
    size = sizes[display]
    drawn = statistics.median(times[display])
    print(f"display / full: size {size / sizes[full]:.3f}x, drawn after "
          f"{drawn / statistics.median(times[full]):.3f}x")
    print(f"goals: <= {GOAL_MB:g} MB: {size:.1f} MB {'met' if size <= GOAL_MB else 'missed'}; "
          f"<= {GOAL_S:g} s: {drawn:.1f} s {'met' if drawn <= GOAL_S else 'missed'}")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
