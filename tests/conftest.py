from __future__ import annotations

import contextlib
import io
import logging
import os
import random
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path
from typing import IO, TYPE_CHECKING, TypeVar

import hypothesis
import hypothesis.core
import numpy as np
import pytest

from rig.sim.gl import headless_default

if TYPE_CHECKING:
    from rig.config import RigConfig

headless_default()  # before any test imports MuJoCo: it reads MUJOCO_GL once
REPO = Path(__file__).resolve().parents[1]
T = TypeVar("T")


os.environ["RERUN_ANALYTICS"] = "false"

# Hypothesis: a few hundred cases per fuzz test and run (more under FOOTPROBE_FUZZ_EXAMPLES), from a seed that is
# printed in the header and shared with the xdist workers (they inherit the environment), so a failure repeats
# with --hypothesis-seed=SEED.
FUZZ_EXAMPLES = int(os.environ.get("FOOTPROBE_FUZZ_EXAMPLES", "200"))
hypothesis.settings.register_profile("footprobe", max_examples=FUZZ_EXAMPLES, deadline=None)
hypothesis.settings.load_profile("footprobe")
FUZZ_SEED = int(os.environ.setdefault("FOOTPROBE_HYPOTHESIS_SEED", str(random.SystemRandom().randrange(2**31))))


def pytest_configure(config: pytest.Config) -> None:
    if config.getoption("--hypothesis-seed") is None:
        hypothesis.core.global_force_seed = FUZZ_SEED  # type: ignore[attr-defined]  # hypothesis's own option sets it so


def pytest_report_header(config: pytest.Config) -> str:
    seed = config.getoption("--hypothesis-seed") or FUZZ_SEED
    return f"hypothesis: {FUZZ_EXAMPLES} cases per fuzz test (FOOTPROBE_FUZZ_EXAMPLES), seed {seed} (--hypothesis-seed)"


def run_cli(*args: str, timeout: float = 300, check: bool = False,
            script: bool = False) -> subprocess.CompletedProcess[str]:
    """`footprobe ARGS`: its exit status, stdout and stderr. In this process (the command line's own `main`, from
    the repository's root, with its signal handlers and log handler undone afterwards), which saves a Python
    start-up and the imports per call; `script`: the installed console script in a child process, as a user
    runs it (`timeout` then bounds it), for the tests that need a process of its own."""
    if script:
        exe = Path(sys.executable).with_name("footprobe")
        cmd = [str(exe)] if exe.exists() else [sys.executable, "-m", "footprobe"]
        proc = subprocess.run([*cmd, *args], capture_output=True, text=True, timeout=timeout, cwd=REPO)
    else:
        proc = _in_process(list(args))
    if check and proc.returncode != 0:
        raise AssertionError(f"footprobe {' '.join(args)} failed ({proc.returncode}):\n{proc.stderr}")
    return proc


def _in_process(args: list[str]) -> subprocess.CompletedProcess[str]:
    from footprobe.cli import main

    out, err = io.StringIO(), io.StringIO()
    handlers = {s: signal.getsignal(s) for s in (signal.SIGINT, signal.SIGTERM)}
    root = logging.getLogger()
    saved = root.handlers[:], root.level
    root.handlers = []  # so that main's logging.basicConfig writes to this call's stderr, as a process would
    cwd = Path.cwd()
    try:
        os.chdir(REPO)
        with contextlib.redirect_stdout(out), contextlib.redirect_stderr(err):
            try:
                code = main(args)
            except SystemExit as exc:  # argparse: --help, or a usage error
                code = exc.code if isinstance(exc.code, int) else 2
    finally:
        os.chdir(cwd)
        root.handlers, level = saved
        root.setLevel(level)
        for s, h in handlers.items():
            signal.signal(s, h)
    return subprocess.CompletedProcess(["footprobe", *args], code, out.getvalue(), err.getvalue())


@pytest.fixture(scope="session")
def sample_log(tmp_path_factory: pytest.TempPathFactory) -> Path:
    from rig.samplelog import record_sample_session

    path = tmp_path_factory.mktemp("sample") / "sample.mcap"
    record_sample_session(path, seconds=2.0)
    return path


# -- waiting for a condition, never for a time -----------------------------------------------------------------
def wait_until(condition: Callable[[], object], timeout_s: float = 10.0, what: str = "the condition") -> None:
    """Poll `condition` until it holds; fail after `timeout_s` (a deadline for a stuck test, not a timing)."""
    deadline = time.monotonic() + timeout_s
    while not condition():
        if time.monotonic() > deadline:
            raise AssertionError(f"{what} did not happen within {timeout_s} s")
        time.sleep(0.001)


def collect(read: Callable[[], list[T]], until: Callable[[list[T]], bool], timeout_s: float = 10.0) -> list[T]:
    """Everything `read()` returns, call after call, until `until(everything)` holds."""
    got: list[T] = []
    wait_until(lambda: got.extend(read()) or until(got), timeout_s, "the expected data")
    return got


class Output:
    """A child's stdout or stderr read on a thread as it comes (tqdm's progress has no newlines), so a test can
    wait for a text with a deadline and still read everything at the end."""

    def __init__(self, stream: IO[str]) -> None:
        self._parts: list[str] = []
        self._thread = threading.Thread(target=self._read, args=(stream,), daemon=True)
        self._thread.start()

    def _read(self, stream: IO[str]) -> None:
        while chunk := stream.read(1):  # one character: a text stream's read(n) waits for all n
            self._parts.append(chunk)

    @property
    def text(self) -> str:
        return "".join(self._parts)

    def wait_for(self, text: str, timeout_s: float = 120.0) -> str:
        wait_until(lambda: text in self.text or not self._thread.is_alive(), timeout_s, f"the output {text!r}")
        assert text in self.text, f"the stream ended before {text!r}:\n{self.text[-2000:]}"
        return self.text

    def lines(self) -> list[str]:
        """The whole lines so far (a line still being written is left out)."""
        return self.text.splitlines(keepends=True)[: self.text.count("\n")]

    def line_with(self, text: str, timeout_s: float = 120.0) -> str:
        """The first whole line that contains `text`."""
        def found() -> str | None:
            return next((line for line in self.lines() if text in line), None)

        wait_until(lambda: found() is not None or not self._thread.is_alive(), timeout_s, f"a line with {text!r}")
        line = found()
        assert line is not None, f"the stream ended before a line with {text!r}:\n{self.text[-2000:]}"
        return line

    def wait_for_lines(self, n: int, timeout_s: float = 120.0) -> list[str]:
        wait_until(lambda: len(self.lines()) >= n or not self._thread.is_alive(), timeout_s, f"{n} lines")
        assert len(self.lines()) >= n, f"the stream ended after {len(self.lines())} lines:\n{self.text[-2000:]}"
        return self.lines()

    def rest(self, timeout_s: float = 60.0) -> str:
        """Everything, once the stream has closed (the process ended)."""
        self._thread.join(timeout_s)
        return self.text


# -- helpers shared by test modules -------------------------------------------------------------------------
def refused(proc: subprocess.CompletedProcess[str], *words: str) -> str:
    """The command refused: exit 2, one `footprobe CMD: error: ...` line naming `words`, no traceback."""
    assert proc.returncode == 2, (proc.returncode, proc.stdout[-1000:], proc.stderr[-2000:])
    assert "Traceback" not in proc.stderr, proc.stderr
    line = proc.stderr.strip().splitlines()[-1]
    assert line.startswith("footprobe ") and "error: " in line, proc.stderr
    for w in words:
        assert w in line, line
    return line


PATIENT = "ft_timeout_s = 0.2\ncan_timeout_s = 0.2\ntracker_timeout_s = 0.2\n"  # 2 cores: the twin shares them


def hardware_toml(twin: RigConfig, path: Path) -> Path:
    """A real rig's file: mode hardware, every address spelled out, no camera. Nothing in it says 'twin'."""
    b, f, t = twin.drives.bus, twin.forcetorque, twin.tracker
    path.write_text(f'name = "bench"\nmode = "hardware"\n'
                    '[drives]\nheartbeat_timeout_s = 2.0\n'  # 2 cores: the twin process shares them
                    f'[drives.bus]\ninterface = "udp_multicast"\nchannel = "{b.channel}"\nport = {b.port}\n'
                    f'[forcetorque]\nhost = "{f.host}"\nport = {f.port}\nhttp_port = {f.http_port}\n'
                    f'[tracker]\nhost = "{t.host}"\nport = {t.port}\n[depth]\nkind = "none"\n')
    return path


def realsense_recording(path: Path, depth_frames: list[np.ndarray], units_m: float, fx: float, fy: float,
                        ppx: float, ppy: float, t0_ms: float, period_ms: float) -> None:
    """A RealSense recording without a camera: pyrealsense2's software device, through its recorder."""
    rs = pytest.importorskip("pyrealsense2")
    h, w = depth_frames[0].shape
    dev = rs.software_device()
    sensor = dev.add_sensor("Depth")
    intr = rs.intrinsics()
    intr.width, intr.height, intr.fx, intr.fy, intr.ppx, intr.ppy = w, h, fx, fy, ppx, ppy
    intr.model, intr.coeffs = rs.distortion.none, [0.0] * 5
    vs = rs.video_stream()
    vs.type, vs.index, vs.uid, vs.width, vs.height, vs.fps, vs.bpp, vs.fmt = rs.stream.depth, 0, 0, w, h, 30, 2, \
        rs.format.z16
    vs.intrinsics = intr
    profile = sensor.add_video_stream(vs)
    sensor.add_read_only_option(rs.option.depth_units, units_m)
    recorder = rs.recorder(str(path), dev)
    sensor.open(profile)
    queue = rs.frame_queue(len(depth_frames))
    sensor.start(queue)
    for i, d in enumerate(depth_frames):
        f = rs.software_video_frame()
        f.pixels, f.bpp, f.stride = np.ascontiguousarray(d, dtype=np.uint16), 2, 2 * w
        f.timestamp, f.domain, f.frame_number = t0_ms + i * period_ms, rs.timestamp_domain.hardware_clock, i
        f.profile = profile.as_video_stream_profile()
        sensor.on_video_frame(f)
        # the next frame only once this one has come through the recorder to the queue: a sensor's frame
        # dispatcher drops frames that arrive while it is busy (a paced loop lost one under load)
        assert queue.wait_for_frame(10_000).get_frame_number() == i
    sensor.stop()
    sensor.close()
    del recorder  # the recording is written when the recorder goes
