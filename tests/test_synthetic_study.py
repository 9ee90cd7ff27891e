"""The paper's synthetic study (§IV.A): what reproduces, and the CLI around it."""

from __future__ import annotations

import json
from pathlib import Path

import numpy as np
import pytest
from sklearn.metrics import adjusted_rand_score

from analysis.cluster import make_estimator
from analysis.features import foothold_features
from analysis.synthetic import synthetic_footholds
from analysis.validity import dunn, scale_features
from tests.conftest import run_cli


def test_f2_separates_the_six_shapes_best() -> None:
    """Fig. 5's conclusion: F2 recovers the six shapes, F1 and F3 do not (90° rotations, 3 seeds)."""
    for seed in range(3):
        patches, shapes = synthetic_footholds(seed=seed, rotation="quarter")
        ari = {}
        for fs in ("F1", "F2", "F3"):
            X = scale_features(foothold_features(patches, (fs,))[0])
            ari[fs] = adjusted_rand_score(shapes, make_estimator("kmeans", 6, seed).fit(X).labels_)
        assert ari["F2"] > 0.95 and ari["F2"] > max(ari["F1"], ari["F3"]) + 0.2, ari


def test_arbitrary_rotations_blur_f2() -> None:
    """Why DI does not pick 6 under arbitrary rotations: the square patch's corners make F2 depend on
    the angle (the min height moves to a corner), so the true partition is far less separated."""
    quarter = [dunn(scale_features(foothold_features(p, ("F2",))[0]), s)
               for p, s in (synthetic_footholds(seed=k, rotation="quarter") for k in range(3))]
    anyrot = [dunn(scale_features(foothold_features(p, ("F2",))[0]), s)
              for p, s in (synthetic_footholds(seed=k, rotation="any") for k in range(3))]
    print(f"Dunn of the true six-shape partition: 90° rotations {np.round(quarter, 2)}, any {np.round(anyrot, 2)}")
    assert min(quarter) > 3 * max(anyrot)


def test_synthetic_json(tmp_path: Path) -> None:
    out = tmp_path / "fig5"
    proc = run_cli("synthetic", "--json", "--out", str(out), check=True)
    tables = json.loads(proc.stdout)["tables"]
    assert [t["method"] for t in tables] == ["kmeans", "fcm"]
    km, fcm = tables
    assert km["features"] == "F2" and km["k"] == list(range(3, 10))
    assert list(km["indices"])[:4] == ["XB", "CH", "DI", "S"]  # Table I
    assert list(fcm["indices"])[:5] == ["PC", "CE", "XB", "DI", "S"]  # Table II
    assert "PC" not in km["indices"] and "CE" not in km["indices"]  # fuzzy indices: Table II only
    for t in tables:
        for key, idx in t["indices"].items():
            assert idx["best"] in ("max", "min") and len(idx["values"]) == 7, key
            assert idx["best_k"] is None or idx["best_k"] in t["k"]
    assert sorted(p.name for p in out.iterdir()) == ["silhouette_F1.png", "silhouette_F2.png", "silhouette_F3.png"]
    assert all(p.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" for p in out.iterdir())


def test_synthetic_text_and_options(tmp_path: Path) -> None:
    args = ("synthetic", "--method", "kmedoids", "--features", "F3", "--k", "4,6", "--out", str(tmp_path))
    text = run_cli(*args, check=True).stdout
    (table,) = json.loads(run_cli(*args, "--json", "--force", check=True).stdout)["tables"]  # its plots exist now
    assert "kmedoids on the synthetic footholds, F3" in text and table["k"] == [4, 6]
    lines = text.splitlines()
    header = lines[1].split()
    assert [line.split()[0] for line in lines[2:4]] == ["4", "6"]  # one row per k asked for
    best = dict(zip(header[1:], next(line for line in lines if line.startswith("  k*")).split()[1:], strict=True))
    for key, idx in table["indices"].items():  # the text's k* row is the JSON's choice
        assert best[key] == ("-" if idx["best_k"] is None else str(idx["best_k"])), key


def test_cluster_on_a_feature_table(tmp_path: Path) -> None:
    patches, shapes = synthetic_footholds(seed=1, rotation="quarter")
    X, names = foothold_features(patches, ("F2",))
    table = tmp_path / "features.csv"
    rows = [",".join(["id", "shape", *names])]
    for i, (s, x) in enumerate(zip(shapes, X, strict=True)):
        rows.append(",".join([str(i), str(s), *(format(float(v), ".17g") for v in x)]))
    rows.append(",".join(["99", "0", "nan", *["1.0"] * (len(names) - 1)]))  # a row with a missing feature
    table.write_text("\n".join(rows) + "\n")
    proc = run_cli("cluster", str(table), "--method", "kmeans", "--k", "3..8", "--json", check=True)
    result = json.loads(proc.stdout)
    assert result["n"] == 48 and result["rows_dropped"] == 1 and result["columns"] == names
    assert "1 rows with missing features left out" in proc.stderr
    assert result["indices"]["DI"]["best"] == "max"
    # the same sweep through the API
    from analysis.validity import sweep

    assert result["indices"]["DI"]["values"] == pytest.approx(sweep(X, "kmeans", range(3, 9)).values["DI"])


@pytest.mark.parametrize("args, message", [
    (["cluster", "nope.csv"], "no such file"),
    (["cluster", "README.md"], ".csv or .parquet"),
    (["synthetic", "--k", "9..3"], "empty cluster range"),
    (["synthetic", "--k", "1000"], "cluster counts"),
])
def test_bad_input_is_a_clear_error(args: list[str], message: str) -> None:
    proc = run_cli(*args)
    assert proc.returncode == 2 and message in proc.stderr and "Traceback" not in proc.stderr


def test_cluster_reads_parquet(tmp_path: Path) -> None:
    import pyarrow as pa
    import pyarrow.parquet as pq

    patches, shapes = synthetic_footholds(seed=2, rotation="quarter")
    X, names = foothold_features(patches, ("F2",))
    table = pa.table({"shape": shapes, **{n: X[:, i] for i, n in enumerate(names)}})
    path = tmp_path / "f.parquet"
    pq.write_table(table, path)
    result = json.loads(run_cli("cluster", str(path), "--k", "6", "--json", check=True).stdout)
    assert result["n"] == 48 and result["columns"] == names and result["k"] == [6]


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_the_paper_reading_picks_six(seed: int) -> None:
    """90° rotations and F2 of the raw heights above a base: DI, S, XB, PC and CE pick the six shapes."""
    from analysis.study import synthetic_study

    km, fcm = synthetic_study("F2", ("kmeans", "fcm"), seed=seed, reading="paper")
    assert {key: km.best_k(key) for key in ("DI", "S", "XB")} == {"DI": 6, "S": 6, "XB": 6}
    fuzzy = ("PC", "CE", "XB", "DI", "S")
    assert {key: fcm.best_k(key) for key in fuzzy} == dict.fromkeys(fuzzy, 6)
    robust = synthetic_study("F2", ("kmeans",), seed=seed, reading="robust")[0]
    assert robust.best_k("DI") != 6  # the robust reading does not reproduce the paper's pattern


def test_synthetic_reading_cli(tmp_path: Path) -> None:
    proc = run_cli("synthetic", "--reading", "paper", "--k", "5..7", "--json", "--out", str(tmp_path), check=True)
    d = json.loads(proc.stdout)
    assert d["reading"]["rotation"] == "quarter" and d["reading"]["mass"] == "raw"
    assert d["ari_k6"]["F2"] == pytest.approx(1.0) and d["ari_k6"]["F2"] > d["ari_k6"]["F1"] + 0.2
    assert sorted(p.name for p in tmp_path.iterdir()) == [f"silhouette_F{i}_paper.png" for i in (1, 2, 3)]
    before = (tmp_path / "silhouette_F2_paper.png").read_bytes()
    again = run_cli("synthetic", "--reading", "paper", "--out", str(tmp_path))
    assert again.returncode != 0 and "--force" in again.stderr  # the plots are not overwritten unasked
    assert (tmp_path / "silhouette_F2_paper.png").read_bytes() == before
