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

from rig.clock import WallClock
from rig.config import RigConfig
from rig.devices import DeviceError

log = logging.getLogger(__name__)


@dataclass
class CheckRow:
    device: str
    identity: str
    rate_hz: float
    status: str
    passed: bool


def _failed(device: str, exc: BaseException) -> CheckRow:
    return CheckRow(device, "-", 0.0, f"{type(exc).__name__}: {exc}", False)


def check_rig(cfg: RigConfig, duration_s: float = 2.0) -> list[CheckRow]:
    """Connect, identify and stream every device; returns one row per device (drives: one per node)."""
    if cfg.mode != "hardware":
        raise ValueError(f"footprobe check brings up real devices: {cfg.name!r} is mode {cfg.mode!r}, not 'hardware'")
    from contract.leg import MARKERS
    from rig.drives.master import DriveChain
    from rig.forcetorque.rdt import NetFTClient
    from rig.tracker.natnet import NatNetClient

    rows: list[CheckRow] = []
    clock = WallClock()
    drives, ft, tracker = DriveChain(cfg.drives), NetFTClient(cfg.forcetorque), NatNetClient(cfg.tracker,
                                                                                            n_markers=len(MARKERS))
    opened: list[Callable[[], None]] = []
    live = {}
    try:
        for name, device, start in (("drives", drives, lambda: _start_drives(drives, clock, cfg)),
                                    ("F/T", ft, ft.connect), ("tracker", tracker, tracker.connect)):
            try:
                start()
                live[name] = device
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


def _start_drives(drives: object, clock: WallClock, cfg: RigConfig) -> None:
    drives.connect()  # type: ignore[attr-defined]
    drives.configure(lambda: clock.advance(cfg.drives.sync_period_s))  # type: ignore[attr-defined]


def _stream(live: dict, clock: WallClock, cfg: RigConfig, duration_s: float) -> dict[str, int]:
    """Run the cycle (drives disabled) for `duration_s`; count what each stream delivered."""
    counts = {"F/T": 0, "tracker": 0, **{f"drive {n.node_id}": 0 for n in cfg.drives.nodes}}
    last = {n.node_id: 0 for n in cfg.drives.nodes}
    period = cfg.drives.sync_period_s
    seen = set()
    for _ in range(round(duration_s / period)):
        if "drives" in live:
            live["drives"].send_commands()
        clock.advance(period)
        t = clock.now_ns()
        if "drives" in live:
            live["drives"].receive(t)
            for node, fb in live["drives"].feedback.items():
                if fb.t_ns != last[node]:
                    counts[f"drive {node}"] += 1
                    last[node] = fb.t_ns
        if "F/T" in live:
            counts["F/T"] += len(live["F/T"].receive(t))
        if "tracker" in live:
            for obs in live["tracker"].receive(t):
                counts["tracker"] += 1
                seen |= {i for i, v in enumerate(obs.visible.tolist()) if v}
    counts["markers seen"] = len(seen)
    return counts


def _rows(live: dict, counts: dict[str, int], cfg: RigConfig, duration_s: float) -> list[CheckRow]:
    rows = []
    if "drives" in live:
        d = live["drives"]
        for n in cfg.drives.nodes:
            rate = counts[f"drive {n.node_id}"] / duration_s
            fb, ident = d.feedback[n.node_id], d.identities.get(n.node_id)
            problems = [f"EMCY 0x{fb.error_code:04X}"] if fb.error_code else []
            if n.node_id not in d.last_heartbeat:
                problems.append("no heartbeat")
            if rate < 0.5 / cfg.drives.sync_period_s:
                problems.append(f"TPDOs at {rate:.0f} Hz, SYNC at {1 / cfg.drives.sync_period_s:.0f} Hz")
            state = fb.state.name if fb.t_ns else "no TPDO"
            rows.append(CheckRow(f"drive {n.node_id} ({n.joint})", ident.describe() if ident else "-", rate,
                                 "; ".join(problems) or f"configured, {state}", not problems))
    if "F/T" in live:
        ft = live["F/T"]
        rate = counts["F/T"] / duration_s
        problems = ([f"{ft.lost} records lost"] if ft.lost else []) + ([] if rate else ["no RDT records"])
        if ft.latest is not None and ft.latest.status:
            problems.append(f"status 0x{ft.latest.status:08X}")
        rows.append(CheckRow(_label("F/T", cfg), f"{ft.counts_per_force:g} counts/N, {ft.counts_per_torque:g} "
                             "counts/N m", rate, "; ".join(problems) or "streaming", not problems))
    if "tracker" in live:
        tr = live["tracker"]
        rate = counts["tracker"] / duration_s
        info = tr.server_info
        ident = (f"{info.application}, NatNet {tr.version[0]}.{tr.version[1]}" if info else
                 f"NatNet {cfg.tracker.natnet_version} (configured)")
        problems = [] if rate else [f"no frames ({tr.describe()})"]
        if rate and counts["markers seen"] < tr.n_markers:
            problems.append(f"{counts['markers seen']} of {tr.n_markers} foot markers seen")
        if tr.malformed:
            problems.append(f"{tr.malformed} malformed frames")
        rows.append(CheckRow(_label("tracker", cfg), ident, rate, "; ".join(problems) or "streaming", not problems))
    return rows


def _camera_row(cfg: RigConfig) -> CheckRow:
    kind = cfg.depth.kind
    if kind == "none":
        return CheckRow("depth camera", "-", 0.0, "none configured (DEMs come from --dem)", True)
    from rig.camera.depth import make_camera

    camera = make_camera(cfg, None)
    try:
        camera.connect()
        start = time.monotonic()
        frames = [camera.grab(0) for _ in range(5)]
        rate = len(frames) / max(time.monotonic() - start, 1e-9)
        K = frames[-1].K
        ident = getattr(camera, "identity", "") or \
            f"fx {K[0, 0]:.1f} fy {K[1, 1]:.1f} cx {K[0, 2]:.1f} cy {K[1, 2]:.1f}"
        return CheckRow(f"depth {kind}", ident, rate, f"{len(frames)} frames", True)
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
