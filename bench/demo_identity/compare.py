"""Two demo reports compared: dem.npz and prediction.npz array by array, bit for bit (a JSON record but for the
report folder's name), labels.parquet column by column, README.md line by line but for wall times, dates and paths.

A restructuring keeps the demo's outputs: run the demo before and after, each with this folder's sitecustomize
first on PYTHONPATH (it starts every simulated bench at one fixed epoch; the demo stamps simulated t = 0 with the
wall clock, and the labels' float arithmetic on absolute times then differs in the last digits), and compare:

    git worktree add /tmp/before BASE && here=$PWD
    (cd /tmp/before && PYTHONPATH=$here/bench/demo_identity:. $here/.venv/bin/python -m footprobe demo --out /tmp/a)
    PYTHONPATH=bench/demo_identity:. .venv/bin/python -m footprobe demo --out /tmp/b
    .venv/bin/python bench/demo_identity/compare.py /tmp/a /tmp/b     # IDENTICAL (exit 0), or what differs (exit 1)
"""

from __future__ import annotations

import re
import sys
from pathlib import Path

import numpy as np
import pyarrow.parquet as pq

WALL = re.compile(r"\d+(\.\d+)? ?(s|ms|min)\b|\d{4}-\d\d-\d\d[T ][\d:.]+|\b\d+(\.\d+)?x real time|in \d+ s|wall[^|]*")


def same_npz(a: Path, b: Path, name: str) -> bool:
    x, y = np.load(a / name, allow_pickle=False), np.load(b / name, allow_pickle=False)
    if sorted(x.files) != sorted(y.files):
        print(f"{name}: the arrays differ: {sorted(set(x.files) ^ set(y.files))}")
        return False

    def same(k: str) -> bool:
        if x[k].dtype.kind == "U" and x[k].shape == ():  # a JSON record: equal but for the report folder's name
            return str(x[k]).replace(str(a), "DIR") == str(y[k]).replace(str(b), "DIR")
        return x[k].dtype == y[k].dtype and x[k].shape == y[k].shape and x[k].tobytes() == y[k].tobytes()

    diff = [k for k in x.files if not same(k)]
    print(f"{name}: {len(x.files)} arrays, " + ("all bit-identical" if not diff else "differ: " + ", ".join(diff)))
    return not diff


def same_labels(a: Path, b: Path) -> bool:
    ta, tb = pq.read_table(a / "labels.parquet"), pq.read_table(b / "labels.parquet")
    def column(t: pq.Table, c: str) -> bytes:  # NaNs compare equal by their bits
        return t.column(c).to_numpy(zero_copy_only=False).tobytes()

    diff = [c for c in ta.column_names if c not in tb.column_names
            or (column(ta, c) != column(tb, c) and ta.column(c).to_pylist() != tb.column(c).to_pylist())]
    diff += [c for c in tb.column_names if c not in ta.column_names]
    print(f"labels.parquet: {ta.num_rows} / {tb.num_rows} rows x {ta.num_columns} columns, "
          + ("all equal" if not diff else "differ: " + ", ".join(diff)))
    return not diff and ta.num_rows == tb.num_rows


def same_readme(a: Path, b: Path) -> bool:
    ra, rb = ([WALL.sub("<t>", line.replace(str(d), "DIR")) for line in (d / "README.md").read_text().splitlines()]
              for d in (a, b))
    diff = [(i, x, y) for i, (x, y) in enumerate(zip(ra, rb, strict=False)) if x != y]
    print(f"README.md: {len(ra)} / {len(rb)} lines, {len(diff)} differ but for wall times, dates and paths")
    for _, x, y in diff[:10]:
        print("  -", x[:150])
        print("  +", y[:150])
    return not diff and len(ra) == len(rb)


def main() -> int:
    a, b = Path(sys.argv[1]), Path(sys.argv[2])
    ok = [same_npz(a, b, "dem.npz"), same_npz(a, b, "prediction.npz"), same_labels(a, b), same_readme(a, b)]
    print("IDENTICAL" if all(ok) else "DIFFERENT")
    return 0 if all(ok) else 1


if __name__ == "__main__":
    sys.exit(main())
