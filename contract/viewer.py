"""The rerun side that the live view (`rig.live`) and the replay (`analysis.replay`) share: the entity
layout (blueprint, timeline, scales) and the viewer process, started on loopback and stopped with us."""

from __future__ import annotations

import ctypes
import os
import shutil
import signal
import socket
import subprocess
import sys
import time
import urllib.parse
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import TYPE_CHECKING

if TYPE_CHECKING:
    import rerun.blueprint as rrb

TIMELINE = "time"
FORCE_SCALE_M_PER_N = 0.002  # arrows: 25 N is 5 cm


def rerun_executable() -> str:
    beside = Path(sys.executable).with_name("rerun")
    found = str(beside) if beside.exists() else shutil.which("rerun")
    if not found:
        raise OSError("the `rerun` executable (from rerun-sdk) was not found; run `make test` or `make demo` "
                       "once to set up the venv")
    return found


def rerun_binary() -> str:
    """The viewer binary itself. The `rerun` console script is a Python wrapper that runs it as a child and
    waits: terminating the wrapper leaves the viewer running, so processes we must stop start the binary."""
    try:
        import rerun_cli
    except ImportError:
        return rerun_executable()
    binary = Path(rerun_cli.__file__).with_name("rerun")
    return str(binary) if binary.exists() else rerun_executable()


def blueprint(explore: bool = False) -> rrb.Blueprint:
    """The layout; `explore` adds the exploration's learning curve (`footprobe explore` logs)."""
    import rerun.blueprint as rrb

    plots = [rrb.TimeSeriesView(origin="/plots/force", name="F/T force (sensor frame)"),
             rrb.TimeSeriesView(origin="/plots/contact", name="contact force and command (world)"),
             rrb.TimeSeriesView(origin="/plots/joints", name="joints")]
    if explore:
        plots.append(rrb.TimeSeriesView(origin="/plots/explore", name="exploration: MAE of the predicted map"))
    return rrb.Blueprint(
        rrb.Horizontal(
            rrb.Spatial3DView(origin="/world", name="rig"),
            rrb.Vertical(*plots),
            rrb.Vertical(
                rrb.Spatial2DView(origin="/world/depth_camera", name="depth"),
                # one image per view: in one view the three maps would be drawn over each other
                rrb.Spatial2DView(origin="/maps/dem", name="DEM"),
                rrb.Horizontal(
                    rrb.Spatial2DView(origin="/maps/clusters", name="clusters"),
                    rrb.Spatial2DView(origin="/maps/prediction", name="μ_F prediction (grey: unknown)"),
                ),
            ),
            column_shares=[3, 2, 2],
        ),
        rrb.TimePanel(state="collapsed"),
        collapse_panels=False,
    )



def web_viewer_url(host: str, web_port: int, grpc_port: int) -> str:
    """The page that opens the served recording (the bare port shows rerun's welcome screen, no data)."""
    grpc_url = f"rerun+http://{host}:{grpc_port}/proxy"
    return f"http://{host}:{web_port}/?url={urllib.parse.quote(grpc_url, safe='')}"


def check_ports(host: str, ports: Mapping[str, int], what: str) -> None:
    """Refuse a taken port before anything is started or opened; `ports` maps each port's option to it."""
    for option, port in ports.items():
        if port == 0:
            continue
        with socket.socket() as s:
            # as the servers themselves bind (Rust's listeners set it on Unix): a port whose only sockets are in
            # TIME-WAIT, after many closed connections, is free to them; a listener on it is still refused
            s.setsockopt(socket.SOL_SOCKET, socket.SO_REUSEADDR, 1)
            try:
                s.bind((host, port))
            except OSError as exc:
                raise OSError(f"cannot serve the {what} on {host}:{port}: {exc.strerror} ({option})") from None


def start_viewer(host: str, grpc_port: int, web_port: int | None = None, files: Sequence[str | os.PathLike[str]] = (),
                 timeout_s: float = 20.0) -> subprocess.Popen[bytes]:
    """The rerun executable as a server (and, with a display, its window) of `files` and what is sent to its
    gRPC port; with `web_port`, the web viewer too. It is the viewer binary itself, not the Python wrapper, so
    that it dies with us."""
    cmd = [rerun_binary(), "--bind", host, "--port", str(grpc_port)]
    if web_port is not None:
        cmd += ["--serve-web", "--web-viewer-port", str(web_port)]
    if files:  # after "--": a file named like an option stays a file
        cmd += ["--", *(str(Path(f).resolve()) for f in files)]
    proc = subprocess.Popen(cmd, env=os.environ | {"RERUN_ANALYTICS": "false"}, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL, preexec_fn=die_with_parent)
    deadline = time.monotonic() + timeout_s
    while not listening(host, grpc_port):
        if proc.poll() is not None or time.monotonic() > deadline:
            proc.kill()
            raise OSError(f"the rerun viewer did not start serving on {host}:{grpc_port}")
        time.sleep(0.1)
    return proc


def listening(host: str, port: int) -> bool:
    with socket.socket() as s:
        s.settimeout(0.2)
        return s.connect_ex((host, port)) == 0


_LIBC = ctypes.CDLL(None) if sys.platform.startswith("linux") else None  # loaded here, never in a forked child
_PR_SET_PDEATHSIG = 1


def die_with_parent(signum: int = signal.SIGTERM) -> None:
    """preexec_fn for the processes footprobe starts (twins, viewers): `signum` when we die, even by SIGKILL."""
    if _LIBC is not None:
        _LIBC.prctl(_PR_SET_PDEATHSIG, int(signum))
