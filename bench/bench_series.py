"""Reading a log's topics as columns: the compiled decoder (logformat.columns) against protobuf's objects, the
baseline, in the same run, interleaved; and the offline labels and the rerun recording of the log with each.

    .venv/bin/python bench/bench_series.py [--log LOG.mcap] [--repeats 3]

The default log is `logs/bench/blocks.mcap`, the 10x10 `blocks` session `bench/bench_predict.py` also uses
(probed on the first run, ~2 min). Every column read both ways is checked equal.
"""

from __future__ import annotations

import argparse
import statistics
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from bench.bench_replay import session  # noqa: E402  # the same 10x10 blocks log, probed once
from logformat.reader import Log  # noqa: E402


def timed(fn: object) -> tuple[float, object]:
    t = time.perf_counter()
    out = fn()  # type: ignore[operator]
    return time.perf_counter() - t, out


def topics(log: Path, repeats: int) -> None:
    with Log.open(log) as reader:
        names = sorted(reader.topics)
        for decoder in (True, False):  # the kernel loaded from numba's cache, the readers' modules imported
            reader.column_decoder = decoder
            reader.series("/session")
        print(f"{'topic':24s} {'rows':>9s} {'decoder':>9s} {'protobuf':>9s}  ratio")
        total = {True: 0.0, False: 0.0}
        for topic in names:
            times: dict[bool, list[float]] = {True: [], False: []}
            columns: dict[bool, object] = {}
            for _ in range(repeats):
                for decoder in (True, False):
                    reader.column_decoder = decoder
                    dt, columns[decoder] = timed(lambda t=topic: reader.series(t))
                    times[decoder].append(dt)
            fast, slow = columns[True], columns[False]
            for k in slow:  # type: ignore[attr-defined]
                a, b = fast[k], slow[k]  # type: ignore[index]
                assert a.dtype == b.dtype and (np.array_equal(a, b, equal_nan=True) if a.dtype.kind == "f"
                                               else list(a) == list(b)), (topic, k)
            m = {d: statistics.median(v) for d, v in times.items()}
            total[True] += m[True]
            total[False] += m[False]
            print(f"{topic:24s} {len(slow['t_ns']):9d} {1e3 * m[True]:7.1f}ms {1e3 * m[False]:7.1f}ms  "  # type: ignore[index]
                  f"{m[True] / max(m[False], 1e-9):.2f}x")
        print(f"{'every topic':24s} {'':9s} {total[True]:8.2f}s {total[False]:8.2f}s  "
              f"{total[True] / total[False]:.2f}x")


def end_to_end(log: Path, repeats: int) -> None:
    """The labels and the rerun recording, each read with and without the decoder (the labels' cache is per
    file: each run reads a fresh copy)."""
    import shutil

    from analysis.labels import label_log
    from analysis.replay import replay

    with tempfile.TemporaryDirectory() as d:
        times: dict[tuple[str, bool], list[float]] = {}
        for k in range(repeats):
            for decoder in (True, False):
                Log.column_decoder = decoder
                copy = Path(d) / f"s{k}{int(decoder)}.mcap"
                shutil.copyfile(log, copy)
                times.setdefault(("labels", decoder), []).append(timed(lambda c=copy: label_log(c))[0])
                rrd = Path(d) / f"r{k}{int(decoder)}.rrd"
                times.setdefault(("replay", decoder), []).append(timed(lambda c=copy, r=rrd: replay(c, save=r))[0])
        Log.column_decoder = True
        for what in ("labels", "replay"):
            fast, slow = statistics.median(times[(what, True)]), statistics.median(times[(what, False)])
            print(f"{what}: decoder {fast:.2f} s, protobuf {slow:.2f} s: {fast / slow:.2f}x")


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--log", type=Path, default=ROOT / "logs" / "bench" / "blocks.mcap")
    ap.add_argument("--repeats", type=int, default=3)
    args = ap.parse_args()
    log = session(args.log)
    print(f"== {log}: every topic's columns (median of {args.repeats})")
    topics(log, args.repeats)
    print("== the offline labels and the rerun recording")
    end_to_end(log, args.repeats)
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
