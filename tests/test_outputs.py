"""Nothing lost: every command that writes follows one output policy (contract/output.py), and bad input is one line.

Each case is one a user hit on an earlier main: a bad argument truncating an existing log, outputs written over
their own input (hard links included), failed writes deleting the path, the reported path not the one written.
"""

from __future__ import annotations

import hashlib
import os
import resource
import signal
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
from pydantic import BaseModel, ValidationError

from tests.conftest import REPO, run_cli


@pytest.fixture(scope="module")
def probe_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("outputs") / "ok.mcap"
    run_cli("probe", "--terrain", "flat", "--footholds", "grid:1x1", "--scan-frames", "2", "-o", str(path),
            check=True)
    return path


def digest(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def one_line_error(proc: subprocess.CompletedProcess[str], command: str) -> str:
    assert proc.returncode == 2, (proc.stdout, proc.stderr)
    lines = proc.stderr.strip().splitlines()
    errors = [line for line in lines if ": error: " in line or "Traceback" in line or "WARNING foxglove" in line]
    # a session's progress and INFO lines may come first; the error is the last line, and the only one
    assert errors == lines[-1:] and lines[-1].startswith(f"footprobe {command}: error: "), proc.stderr
    return lines[-1]


def leftovers(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.iterdir() if p.name.startswith(".") or p.name.endswith(".partial"))


# -- data loss ---------------------------------------------------------------------------------------------
def test_a_bad_argument_leaves_an_existing_log_alone(probe_log: Path, tmp_path: Path) -> None:
    victim = tmp_path / "v.mcap"
    victim.write_bytes(probe_log.read_bytes())
    before = digest(victim)
    for bad in (["--terrain", "incline:99"], ["--footholds", "grid:0x1"], ["--scan-frames", "-1"]):
        proc = run_cli("probe", *bad, "--force", "-o", str(victim))
        assert proc.returncode == 2, proc.stderr
        assert digest(victim) == before and leftovers(tmp_path) == []


def test_existing_outputs_need_force(probe_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "scan.mcap"
    out.write_bytes(b"precious")
    line = one_line_error(run_cli("scan", "--frames", "1", "-o", str(out)), "scan")
    assert "exists" in line and "--force" in line and out.read_bytes() == b"precious"
    proc = run_cli("scan", "--frames", "1", "-o", str(out), "--force", check=True)
    assert str(out) in proc.stdout and out.read_bytes()[:5] == b"\x89MCAP" and leftovers(tmp_path) == []
    kept = tmp_path / "kept.npz"
    kept.write_bytes(b"an earlier prediction")
    for args in (["predict", "--train", str(probe_log), "--target", str(probe_log), "-o", str(kept)],
                 ["predict", "--train", str(probe_log), "--target", str(probe_log), "-o", str(tmp_path / "p.npz"),
                  "--png", str(kept)],
                 ["dem", str(probe_log), "-o", str(kept)], ["label", str(probe_log), "-o", str(kept)],
                 ["recover", str(probe_log), "-o", str(kept)], ["replay", str(probe_log), "--save", str(kept)]):
        assert "exists" in one_line_error(run_cli(*args), args[0])
    assert kept.read_bytes() == b"an earlier prediction"
    demo = tmp_path / "demo"
    demo.mkdir()
    (demo / "README.md").write_text("an earlier demo")
    assert "--force" in one_line_error(run_cli("demo", "--out", str(demo)), "demo")
    assert (demo / "README.md").read_text() == "an earlier demo"


@pytest.mark.parametrize("command", ["label", "replay", "recover"])
def test_no_command_writes_over_its_input(probe_log: Path, tmp_path: Path, command: str) -> None:
    log = tmp_path / "v.mcap"
    log.write_bytes(probe_log.read_bytes())
    link = tmp_path / "h.mcap"
    os.link(log, link)  # the same file under another name: compared by inode, not by path
    before = digest(log)
    flag = "--save" if command == "replay" else "-o"
    for target in (log, link, tmp_path / "." / "v.mcap"):
        line = one_line_error(run_cli(command, str(log), flag, str(target), "--force"), command)
        assert "is the input" in line
    assert digest(log) == before and leftovers(tmp_path) == []


def test_recover_never_replaces_a_good_log(probe_log: Path, tmp_path: Path) -> None:
    cut = tmp_path / "t.mcap"
    cut.write_bytes(probe_log.read_bytes()[: probe_log.stat().st_size // 2])
    good = tmp_path / "good.mcap"
    good.write_bytes(probe_log.read_bytes())
    line = one_line_error(run_cli("recover", str(cut), "-o", str(good)), "recover")
    assert "exists" in line and digest(good) == digest(probe_log)


def _run_limited(args: list[str], limit_bytes: int) -> subprocess.CompletedProcess[str]:
    """footprobe on a disk that is full after `limit_bytes` per file (writes past it fail with EFBIG)."""
    def limit() -> None:
        signal.signal(signal.SIGXFSZ, signal.SIG_IGN)
        resource.setrlimit(resource.RLIMIT_FSIZE, (limit_bytes, limit_bytes))

    return subprocess.run([sys.executable, "-m", "footprobe", *args], capture_output=True, text=True, cwd=REPO,
                          preexec_fn=limit, timeout=300, env=os.environ | {"RERUN_ANALYTICS": "false"})


def test_a_failed_write_keeps_the_old_file_and_leaves_no_partial(probe_log: Path, tmp_path: Path) -> None:
    out = tmp_path / "labels.parquet"
    out.write_bytes(b"the labels of yesterday")
    proc = _run_limited(["label", str(probe_log), "-o", str(out), "--force"], 600)
    one_line_error(proc, "label")
    assert out.read_bytes() == b"the labels of yesterday" and leftovers(tmp_path) == []


def test_replay_save_failures_are_one_line_and_leave_nothing(probe_log: Path, tmp_path: Path) -> None:
    folder = tmp_path / "adir"
    folder.mkdir()
    assert "is a folder" in one_line_error(run_cli("replay", str(probe_log), "--save", str(folder)), "replay")
    below_a_file = tmp_path / "afile" / "r.rrd"
    below_a_file.parent.write_text("")
    assert "not a folder" in one_line_error(run_cli("replay", str(probe_log), "--save", str(below_a_file)),
                                            "replay")
    full = tmp_path / "full.rrd"
    one_line_error(_run_limited(["replay", str(probe_log), "--save", str(full)], 200_000), "replay")
    assert not full.exists() and leftovers(tmp_path) == []
    odd = tmp_path / "--odd.rrd"  # a name rerun would take for an option
    run_cli("replay", str(probe_log), f"--save={odd}", check=True)
    assert odd.stat().st_size > 10_000


def test_dem_reports_the_path_it_writes(probe_log: Path, tmp_path: Path) -> None:
    proc = run_cli("dem", str(probe_log), "-o", str(tmp_path / "out"), check=True)
    assert proc.stdout.splitlines()[0].endswith(f"-> {tmp_path / 'out.npz'}") and (tmp_path / "out.npz").exists()
    assert not (tmp_path / "out").exists()


def test_a_full_disk_during_probe_is_one_line_and_recoverable(tmp_path: Path) -> None:
    out = tmp_path / "p.mcap"
    proc = _run_limited(["probe", "--terrain", "flat", "--footholds", "grid:2x1", "--scan-frames", "1", "-o",
                         str(out)], 400_000)
    line = one_line_error(proc, "probe")
    partial = tmp_path / "p.mcap.partial"
    assert not out.exists() and f"footprobe recover {partial}" in line
    fixed = tmp_path / "fixed.mcap"
    run_cli("recover", str(partial), "-o", str(fixed), check=True)
    assert run_cli("info", str(fixed)).returncode == 0


# -- bounded inputs ----------------------------------------------------------------------------------------
def test_unbounded_inputs_are_refused_before_they_run(tmp_path: Path, probe_log: Path) -> None:
    protocol = tmp_path / "slow.toml"
    protocol.write_text("settle_s = 1e9\n")
    assert "settle_s" in one_line_error(run_cli("probe", "--protocol", str(protocol), "-o", str(tmp_path / "a.mcap")),
                                        "probe")
    protocol.write_text("normal_ramp_n_per_s = 0.01\n")
    assert "normal ramp" in one_line_error(run_cli("probe", "--protocol", str(protocol)), "probe")
    line = one_line_error(run_cli("probe", "--footholds", "grid:100x100", "-o", str(tmp_path / "b.mcap")), "probe")
    assert "10000 probes" in line and "--max-hours" in line
    for extra in (["--cell", "0.01"], ["--extent=-100,100,-100,100"]):
        line = one_line_error(run_cli("dem", str(probe_log), *extra, "-o", str(tmp_path / "d.npz")), "dem")
        assert "cells" in line
    rig = tmp_path / "rig.toml"
    rig.write_text("[depth]\nwidth = 100000\nheight = 100000\n")
    assert "depth.width" in one_line_error(run_cli("scan", "--rig", str(rig), "-o", str(tmp_path / "c.mcap")), "scan")
    assert leftovers(tmp_path) == [] and not any(tmp_path.glob("*.mcap"))


@pytest.mark.parametrize("args", [["twin", "--duration", "-5"], ["twin", "--duration", "nan"],
                                  ["label", "x.mcap", "--tolerance", "-1"], ["probe", "--friction", "inf"],
                                  ["probe", "--bogus"], ["dem"]])
def test_bad_arguments_are_one_line_pointing_to_help(args: list[str]) -> None:
    line = one_line_error(run_cli(*args), args[0])
    assert f"footprobe {args[0]} --help" in line


def _float_fields(model: type[BaseModel], prefix: str = "") -> list[str]:
    out = []
    for name, info in model.model_fields.items():
        ann = info.annotation
        if isinstance(ann, type) and issubclass(ann, BaseModel):
            out += _float_fields(ann, f"{prefix}{name}.")
        elif "float" in str(ann):
            out.append(prefix + name)
    return out


def test_every_float_setting_refuses_inf_and_nan() -> None:
    from analysis.dem import DemParams
    from analysis.features import FeatureParams
    from analysis.prediction import PredictParams
    from contract.probemaths import ProbeProtocol
    from logformat.header import RecorderConfig
    from rig.config import RigConfig
    from rig.live import LiveConfig

    checked = 0
    for model in (RigConfig, ProbeProtocol, DemParams, FeatureParams, PredictParams, LiveConfig, RecorderConfig):
        for path in _float_fields(model):
            *parents, leaf = path.split(".")
            for bad in (float("inf"), float("nan")):
                data: dict = {}
                node = data
                for p in parents:
                    node = node.setdefault(p, {})
                default = _default(model, path)
                node[leaf] = [bad] * len(default) if isinstance(default, tuple) else bad
                with pytest.raises(ValidationError):
                    model.model_validate(data)
                checked += 1
    assert checked > 100  # every float of the rig config, the protocol and the analysis parameters


def _default(model: type[BaseModel], path: str) -> object:
    value: object = model()
    for part in path.split("."):
        value = getattr(value, part)
    return value


# -- malformed input files ---------------------------------------------------------------------------------
def test_malformed_input_files_are_one_line(tmp_path: Path, probe_log: Path) -> None:
    csv = tmp_path / "f.csv"
    csv.write_text("x,y\n0.0,0.0\n0.01\n")
    assert "row 3" in one_line_error(run_cli("probe", "--footholds", str(csv), "-o", str(tmp_path / "a.mcap")),
                                     "probe")
    cell = tmp_path / "cell.npz"
    np.savez(cell, heights=np.zeros((20, 20)), cell_size=np.array([1e-3, 2e-3]))
    assert "cell_size must be one number" in one_line_error(run_cli("probe", "--terrain", str(cell)), "probe")
    npy = tmp_path / "plain.npz"
    with open(npy, "wb") as f:
        np.save(f, np.zeros((20, 20)))
    assert ".npy array" in one_line_error(run_cli("probe", "--terrain", str(npy)), "probe")
    assert ".npy array" in one_line_error(run_cli("predict", "--train", str(probe_log), "--target", str(npy), "-o",
                                                  str(tmp_path / "p.npz")), "predict")
    assert ".npy array" in one_line_error(run_cli("replay", str(probe_log), "--prediction", str(npy), "--save",
                                                  str(tmp_path / "r.rrd")), "replay")
    assert leftovers(tmp_path) == [] and not (tmp_path / "r.rrd").exists() and not (tmp_path / "p.npz").exists()


# -- the log contract ----------------------------------------------------------------------------------------
def test_metadata_names_are_unique(tmp_path: Path) -> None:
    from contract.errors import RecorderError
    from contract.terrain import load_terrain
    from logformat.writer import Recorder
    from rig.session import attach_ground_truth

    with Recorder(tmp_path / "m.mcap", handle_sigterm=False) as rec:
        for angle in (0, 10, 20):  # the incline: one simulation per angle
            attach_ground_truth(rec, load_terrain(f"incline:{angle}"))
        with pytest.raises(RecorderError, match="already has"):
            rec.add_metadata("footprobe.terrain", {})
    from logformat.reader import Log

    with Log.open(tmp_path / "m.mcap") as log:
        names = [m.name for m in log.summary.metadata_indexes]
        assert len(names) == len(set(names))
        assert [log.metadata()[n]["name"] for n in ("footprobe.terrain", "footprobe.terrain.2",
                                                     "footprobe.terrain.3")] == ["incline:0", "incline:10",
                                                                                "incline:20"]


def test_wrench_stamps_never_repeat_or_go_back(probe_log: Path) -> None:
    from logformat.reader import Log
    from rig.rig import wrench_stamps

    assert wrench_stamps(3, 10_000_000, 1000.0, 0) == [8_000_000, 9_000_000, 10_000_000]
    # a restarted stream's backlog arriving 1 ms after the last record: spread over that 1 ms, not before it
    assert wrench_stamps(2, 10_000_000, 1000.0, 9_000_000) == [9_500_000, 10_000_000]
    epoch = 1_798_164_084_964_200_123  # a date: the same stamps after it, to the ns (a float of it steps by 256 ns)
    for n, rate, previous in ((3, 7000.0, 0), (4, 1000.0, 9_000_000), (3, 7000.0, 9_900_000)):
        assert [s - epoch for s in wrench_stamps(n, epoch + 10_000_000, rate, epoch + previous)] == \
            wrench_stamps(n, 10_000_000, rate, previous)
    assert np.all(np.diff([9_999_999, *wrench_stamps(3, 10_000_000, 1000.0, 9_999_999)]) > 0)  # 3 in 1 ns: still after
    with Log.open(probe_log) as log:
        stamps = [m.timestamp.ToNanoseconds() for _, _, m in log.messages("/ft/wrench")]
        seq = log.series("/ft/wrench", ["rdt_sequence"])["rdt_sequence"]
    assert np.all(np.diff(stamps) > 0)
    assert np.sum(seq == 1) >= 1  # the session restarted the stream at least once (after the scan)


def test_a_rig_that_never_answers_leaves_the_old_log(probe_log: Path, tmp_path: Path) -> None:
    rig = tmp_path / "rig.toml"  # a real rig's config, with nothing behind its addresses
    rig.write_text('mode = "hardware"\n[drives.bus]\ninterface = "udp_multicast"\nchannel = "239.74.163.2"\n')
    out = tmp_path / "kept.mcap"
    out.write_bytes(probe_log.read_bytes())
    line = one_line_error(run_cli("probe", "--rig", str(rig), "--scan-frames", "0", "--footholds", "grid:1x1",
                                  "-o", str(out), "--force"), "probe")
    assert "no answer" in line and digest(out) == digest(probe_log) and leftovers(tmp_path) == []
