"""The bring-up check of a real rig (``footprobe check --rig RIG.toml``): every device of a hardware-mode config
connected, its identity read, the drives configured but never enabled, every stream sampled for a few seconds.

Each device is checked on its own, so one that fails does not hide the others. The drives run their full start-up
(identity, modes, PDO mapping, timing, heartbeats) and then only ever receive "disable voltage": they stream
their TPDOs for the check and are never enabled.
"""

from __future__ import annotations

import logging
import time
from collections.abc import Callable
from dataclasses import dataclass

from contract.errors import DeviceError
from rig.clock import WallClock
from rig.config import RigConfig
from rig.devices import Device
from rig.drives.base import Drives
from rig.forcetorque.base import ForceTorqueSensor
from rig.registry import make_camera, make_drives, make_forcetorque, make_tracker
from rig.tracker.base import Tracker

log = logging.getLogger(__name__)


@dataclass
class CheckRow:
    device: str
    identity: str
    rate_hz: float
    status: str
    passed: bool


def _failed(device: str, exc: BaseException) -> CheckRow:
    return CheckRow(device, "-", 0.0, " ".join(f"{type(exc).__name__}: {exc}".split()), False)  # a row is a line


def check_rig(cfg: RigConfig, duration_s: float = 2.0) -> list[CheckRow]:
    """Connect, identify and stream every device; returns one row per device (drives: one per node)."""
    if cfg.mode != "hardware":
        raise ValueError(f"footprobe check brings up real devices: {cfg.name!r} is mode {cfg.mode!r}, not 'hardware'")
    rows: list[CheckRow] = []
    clock = WallClock()
    drives, ft, tracker = make_drives(cfg), make_forcetorque(cfg), make_tracker(cfg)
    opened: list[Callable[[], None]] = []
    live = _Live()
    try:
        starts: tuple[tuple[str, Device, Callable[[], None]], ...] = (
            ("drives", drives, lambda: _start_drives(drives, clock, cfg)), ("F/T", ft, ft.connect),
            ("tracker", tracker, tracker.connect))
        for name, device, start in starts:
            try:
                start()
                setattr(live, {"drives": "drives", "F/T": "ft", "tracker": "tracker"}[name], device)
            except (DeviceError, OSError, ValueError) as exc:
                rows += [_failed(f"drive {n.node_id} ({n.joint})", exc) for n in cfg.drives.nodes] \
                    if name == "drives" else [_failed(_label(name, cfg), exc)]
            opened.append(device.disconnect)
        counts = _stream(live, clock, cfg, duration_s)
        rows += _rows(live, counts, cfg, duration_s)
        rows.append(_camera_row(cfg))
    finally:
        for close in reversed(opened):
            try:
                close()
            except Exception as exc:  # closing must reach every device
                log.warning("closing after the check: %s", exc)
    order = {"drive": 0, "F/T": 1, "tracker": 2, "depth": 3}
    return sorted(rows, key=lambda r: order.get(r.device.split(" ")[0], 9))


def _label(name: str, cfg: RigConfig) -> str:
    if name == "F/T":
        return f"F/T {cfg.forcetorque.host}:{cfg.forcetorque.port}"
    t = cfg.tracker
    return f"tracker {t.multicast_group or t.host}:{t.port}"


def _start_drives(drives: Drives, clock: WallClock, cfg: RigConfig) -> None:
    drives.connect()
    drives.configure(lambda: clock.advance(cfg.drives.sync_period_s))


@dataclass
class _Live:
    """The devices that connected."""

    drives: Drives | None = None
    ft: ForceTorqueSensor | None = None
    tracker: Tracker | None = None


def _stream(live: _Live, clock: WallClock, cfg: RigConfig, duration_s: float) -> dict[str, int]:
    """Run the cycle (drives disabled) for `duration_s`; count what each stream delivered."""
    counts = {"F/T": 0, "tracker": 0, **{f"drive {n.node_id}": 0 for n in cfg.drives.nodes}}
    answered = live.drives.answers.copy() if live.drives else None
    period = cfg.drives.sync_period_s
    seen: set[int] = set()
    for _ in range(round(duration_s / period)):
        if live.drives:
            live.drives.send_commands()
        clock.advance(period)
        t = clock.now_ns()
        if live.drives:
            live.drives.receive(t)
        if live.ft:
            counts["F/T"] += len(live.ft.receive(t))
        if live.tracker:
            for obs in live.tracker.receive(t):
                counts["tracker"] += 1
                seen |= {i for i, v in enumerate(obs.visible.tolist()) if v}
    if live.drives and answered is not None:  # SYNCs answered, whichever tick their TPDOs arrived in
        for n, k in zip(cfg.drives.nodes, (live.drives.answers - answered).tolist(), strict=True):
            counts[f"drive {n.node_id}"] = k
    counts["markers seen"] = len(seen)
    return counts


def _rows(live: _Live, counts: dict[str, int], cfg: RigConfig, duration_s: float) -> list[CheckRow]:
    rows = []
    if (d := live.drives) is not None:
        for n in cfg.drives.nodes:
            rate = counts[f"drive {n.node_id}"] / duration_s
            fb = d.feedback[n.node_id]
            problems = [f"EMCY 0x{fb.error_code:04X}"] if fb.error_code else []
            if not d.heartbeat_seen(n.node_id):
                problems.append("no heartbeat")
            if rate < 0.5 / cfg.drives.sync_period_s:
                problems.append(f"TPDOs at {rate:.0f} Hz, SYNC at {1 / cfg.drives.sync_period_s:.0f} Hz")
            state = fb.state.name if fb.t_ns else "no TPDO"
            rows.append(CheckRow(f"drive {n.node_id} ({n.joint})", d.node_identity(n.node_id), rate,
                                 "; ".join(problems) or f"configured, {state}", not problems))
    if (ft := live.ft) is not None:
        rate = counts["F/T"] / duration_s
        problems = ([f"{ft.lost} records lost"] if ft.lost else []) + ([] if rate else ["no RDT records"])
        if ft.latest is not None and ft.latest.status:
            problems.append(f"status 0x{ft.latest.status:08X}")
        rows.append(CheckRow(_label("F/T", cfg), ft.identity(), rate, "; ".join(problems) or "streaming", not problems))
    if (tr := live.tracker) is not None:
        rate = counts["tracker"] / duration_s
        ident = tr.identity()
        problems = [] if rate else [f"no frames ({tr.describe()})"]
        if rate and counts["markers seen"] < tr.n_markers:
            problems.append(f"{counts['markers seen']} of {tr.n_markers} foot markers seen")
        if tr.malformed:
            problems.append(f"{tr.malformed} malformed frames")
        rows.append(CheckRow(_label("tracker", cfg), ident, rate, "; ".join(problems) or "streaming", not problems))
    return rows


def _camera_row(cfg: RigConfig) -> CheckRow:
    kind = cfg.depth.kind
    if not cfg.depth.present:
        return CheckRow("depth camera", "-", 0.0, "none configured (DEMs come from --dem)", True)
    camera = make_camera(cfg)
    try:
        camera.connect()
        start = time.monotonic()
        frames = [f for _ in range(5) if (f := camera.grab(0)) is not None]
        rate = len(frames) / max(time.monotonic() - start, 1e-9)
        return CheckRow(f"depth {kind}", camera.identity(), rate, f"{len(frames)} frames", bool(frames))
    except Exception as exc:  # the camera SDKs raise their own types
        return _failed(f"depth {kind}", exc)
    finally:
        camera.disconnect()


def format_table(rows: list[CheckRow]) -> str:
    head = ("device", "identity", "rate", "status", "result")
    body = [(r.device, r.identity, f"{r.rate_hz:.0f} Hz" if r.rate_hz else "-", r.status,
             "PASS" if r.passed else "FAIL") for r in rows]
    widths = [max(len(str(x)) for x in col) for col in zip(head, *body, strict=False)]
    line = lambda cells: "  ".join(str(c).ljust(w) for c, w in zip(cells, widths, strict=True)).rstrip()  # noqa: E731
    return "\n".join([line(head), line(["-" * w for w in widths]), *map(line, body)])
