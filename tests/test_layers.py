"""One-way layers: footprobe/ stands on rig/ and analysis/, which stand on contract/ and never on each other;
no import circles; the analysis and `footprobe info` load no device stack."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import grimp
import numpy as np

from tests.conftest import REPO

PACKAGES = ("contract", "logformat", "rig", "analysis", "ros", "footprobe")
HEAVY = ("can", "canopen", "mujoco", "foxglove", "pyrealsense2")
# What the contract stands on (contract/__init__.py, the README's layout): at import, and inside functions only.
CONTRACT_AT_IMPORT = {"numpy", "scipy", "numba", "pydantic", "pydantic_core"}
CONTRACT_IN_FUNCTIONS = {"rerun", "rerun_cli", "matplotlib"}


def _loaded_after(module: str, env: dict[str, str] | None = None) -> set[str]:
    code = f"import sys, json, {module}; print(json.dumps(sorted(sys.modules)))"
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO,
                         env=env)
    return set(json.loads(out.stdout))


def _strongly_connected(graph: grimp.ImportGraph) -> list[list[str]]:
    """Tarjan's components of more than one module: the import circles."""
    index: dict[str, int] = {}
    low: dict[str, int] = {}
    stack: list[str] = []
    on_stack: set[str] = set()
    circles: list[list[str]] = []

    def visit(v: str) -> None:
        index[v] = low[v] = len(index)
        stack.append(v)
        on_stack.add(v)
        for w in graph.find_modules_directly_imported_by(v):
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on_stack:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            component = []
            while (w := stack.pop()) != v:
                on_stack.discard(w)
                component.append(w)
            on_stack.discard(v)
            if component:
                circles.append(sorted([v, *component]))

    for module in sorted(graph.modules):
        if module not in index:
            visit(module)
    return circles


def test_the_import_graph_has_no_circle() -> None:
    """Every import counts: at module level, inside functions and under TYPE_CHECKING."""
    graph = grimp.build_graph(*PACKAGES, exclude_type_checking_imports=False)
    assert len(graph.modules) > 80  # the packages were found
    assert _strongly_connected(graph) == []


def test_the_contract_stands_on_what_it_says() -> None:
    graph = grimp.build_graph("contract", include_external_packages=True)
    external = {m for m in graph.modules if not m.startswith("contract") and m not in sys.stdlib_module_names
                and graph.find_modules_that_directly_import(m)}
    assert external - CONTRACT_AT_IMPORT - CONTRACT_IN_FUNCTIONS == set()
    code = ("import importlib, json, pkgutil, sys, contract\n"
            "for m in pkgutil.walk_packages(contract.__path__, 'contract.'): importlib.import_module(m.name)\n"
            "print(json.dumps(sorted({m.split('.')[0] for m in sys.modules})))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    loaded = set(json.loads(out.stdout))
    assert loaded >= CONTRACT_AT_IMPORT  # the packages were found, and the list names what is really loaded
    assert loaded & CONTRACT_IN_FUNCTIONS == set()


def test_the_circle_finder_finds_a_circle() -> None:
    graph = grimp.ImportGraph()
    for a, b in (("p.a", "p.b"), ("p.b", "p.c"), ("p.c", "p.a"), ("p.c", "p.d")):
        graph.add_import(importer=a, imported=b)
    assert _strongly_connected(graph) == [["p.a", "p.b", "p.c"]]


def test_importing_the_analysis_sets_no_environment() -> None:
    """`import analysis.labels` leaves MUJOCO_GL unset and loads neither python-can nor MuJoCo."""
    env = {k: v for k, v in os.environ.items() if k not in ("MUJOCO_GL", "DISPLAY", "WAYLAND_DISPLAY")}
    code = ("import os, sys, json, analysis.labels; print(json.dumps([os.environ.get('MUJOCO_GL'), "
            f"sorted(m for m in sys.modules if m.split('.')[0] in {HEAVY!r})]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO, env=env)
    assert json.loads(out.stdout) == [None, []]


def test_footprobe_info_loads_no_device_stack(sample_log) -> None:
    """The command line imports its handlers' stacks only when they run: `info` stays light."""
    code = ("import contextlib, io, json, sys, time; t = time.perf_counter(); from footprobe.cli import main\n"
            f"with contextlib.redirect_stdout(io.StringIO()): rc = main(['info', {str(sample_log)!r}])\n"
            "print(json.dumps([rc, time.perf_counter() - t, sorted({m.split('.')[0] for m in sys.modules})]))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    rc, seconds, loaded = json.loads(out.stdout)
    print(f"footprobe info in-process: {seconds:.3f} s")
    assert rc == 0
    assert sorted(set(loaded) & {*HEAVY, "open3d", "sklearn", "rerun", "distributed"}) == []


def test_the_analysis_loads_no_device_stack() -> None:
    """All five in one process: what each loads alone is a part of what they load together."""
    modules = ("analysis.labels", "analysis.predict", "analysis.replay", "analysis.dem", "analysis.exploration")
    loaded = _loaded_after(", ".join(modules))
    assert set(modules) <= loaded
    heavy = sorted(m for m in loaded if m.split(".")[0] in (*HEAVY, "rig"))
    assert heavy == [], f"the analysis loads {heavy}"


def test_building_the_command_line_loads_no_analysis_stack() -> None:
    """Every footprobe process builds the parser, the twin's real-time one too: with sklearn, scipy and open3d
    loaded there its full garbage collections took 119 ms instead of 51, and the hardware-mode probe failed."""
    code = ("import sys, json, footprobe.cli as c; c._build_parser(); "
            "print(json.dumps(sorted(m for m in sys.modules if m.split('.')[0] in ('sklearn', 'scipy', 'open3d', "
            "'analysis'))))")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True, cwd=REPO)
    assert json.loads(out.stdout) == ["analysis", "analysis.choices"]  # the choices' names, which import nothing


def test_the_import_contracts_hold() -> None:
    proc = subprocess.run([str(REPO / ".venv" / "bin" / "lint-imports")] if (REPO / ".venv" / "bin").exists()
                          else ["lint-imports"], capture_output=True, text=True, cwd=REPO)
    assert proc.returncode == 0 and "0 broken" in proc.stdout, proc.stdout


def test_the_log_formats_quaternions_are_mujocos() -> None:
    import mujoco
    from scipy.spatial.transform import Rotation

    from logformat.wellknown import _rotation_to_quaternion

    for R in Rotation.random(500, random_state=1).as_matrix():
        ours = np.array(_rotation_to_quaternion(R))
        theirs = np.empty(4)
        mujoco.mju_mat2Quat(theirs, R.ravel())
        theirs = np.roll(theirs, -1) * np.sign(theirs[0] or 1.0)  # (w, x, y, z) -> (x, y, z, w), w >= 0
        np.testing.assert_allclose(ours, theirs, atol=1e-12)


def test_the_replayed_foot_path_skips_frames_with_an_occluded_marker(tmp_path) -> None:
    from analysis.labels import MARKER_COLUMNS, marker_centroids
    from analysis.replay import foot_trajectory
    from logformat.messages.markers_pb2 import MarkerSample
    from logformat.reader import Log
    from logformat.writer import Recorder

    path = tmp_path / "occluded.mcap"
    with Recorder(path, handle_sigterm=False) as rec:
        for frame in range(5):
            t = 10**18 + frame * 5_000_000
            for m in range(3):
                occluded = frame == 2 and m == 1  # its row carries the stale position (9, 9, 9)
                x = 9.0 if occluded else 0.001 * frame + 0.01 * m
                rec.write("/tracker/markers", MarkerSample(marker_id=m, x=x, y=9.0 if occluded else 0.0,
                                                           z=9.0 if occluded else 0.05, visible=not occluded), t)
    with Log.open(path) as log:
        markers = log.series("/tracker/markers", MARKER_COLUMNS)
    path_xyz = foot_trajectory(markers)
    frames, centroid = marker_centroids(markers)
    assert len(path_xyz) == 4 and np.all(np.abs(path_xyz) < 1)  # not the stale row's 9 m
    np.testing.assert_allclose(path_xyz, centroid)
    assert 10**18 + 2 * 5_000_000 not in frames


def test_the_readmes_layout_names_every_module() -> None:
    """README.md's layout block names each package, each subfolder and each module's file (a new module without a
    line there fails here), and no file that is gone."""
    import re

    readme = (REPO / "README.md").read_text()
    block = readme.split("## Layout", 1)[1].split("```", 2)[1]
    named = set(re.findall(r"[\w.]+\.py\b", block))
    folders = set(re.findall(r"\b(\w+)/", block))
    modules = {p for pkg in PACKAGES for p in (REPO / pkg).rglob("*.py")
               if p.name not in ("__init__.py", "__main__.py") and "messages" not in p.parts
               and p.parent.name != "commands"}  # "commands/ (one module per command)"
    missing = sorted(str(p.relative_to(REPO)) for p in modules if p.name not in named)
    assert missing == [], f"README.md's layout does not name {missing}"
    assert set(PACKAGES) <= folders
    subfolders = {p.parent.name for p in modules if p.parent.name not in PACKAGES}
    assert subfolders <= folders, subfolders - folders
    every = {p.name for p in modules} | {"pyproject.toml"}
    gone = sorted(n for n in named if n not in every and not n.startswith(("rig.", "analysis.")))
    assert gone == [], f"README.md's layout names files that are gone: {gone}"
