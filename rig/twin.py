"""The twin: the simulated bench behind device emulators that speak the real protocols.

The drives answer CANopen on a python-can bus, the F/T streams ATI RDT over UDP, the tracker sends
NatNet frames over UDP. The rig's code talks to them through the same clients it uses on hardware
(``mode = "twin"``); ``mode = "sim"`` skips the wire and reads the same bench directly.

Two time modes, the same protocol stack:
- lock-step (default): the rig's clock steps the twin (``LockstepClock``), simulated time, as fast as
  the machine allows; transports are in-process (virtual CAN) and loopback UDP on ephemeral ports;
- real-time: ``footprobe twin`` runs :meth:`VirtualRig.serve_forever` in its own process, paced to the
  wall clock, on the configured transports (udp_multicast CAN, RDT on 127.0.0.1:49152, NatNet 1511).
"""

from __future__ import annotations

import argparse
import contextlib
import logging
import signal
import socket
import sys
import time
import uuid

import can
import numpy as np

from contract.terrain import Terrain
from rig.clock import freeze_heap
from rig.config import RigConfig
from rig.drives import canopen as co
from rig.drives.master import open_bus
from rig.sim.bench import Faults, SimBench
from rig.sim.camera import CameraFactory, simulated_camera
from rig.sim.canbus import DriveNetwork
from rig.sim.gl import headless_default
from rig.sim.natnet import NatNetEmulator
from rig.sim.netft import NetFTEmulator

__all__ = ["VirtualRig", "free_tcp_port", "free_udp_port"]

log = logging.getLogger(__name__)


def free_tcp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


def free_udp_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return int(s.getsockname()[1])


class VirtualRig(SimBench):
    def __init__(self, cfg: RigConfig, *, lockstep: bool = True, terrain: Terrain | None = None,
                 faults: Faults | None = None, epoch_ns: int | None = None,
                 camera: CameraFactory = simulated_camera) -> None:
        if lockstep:
            cfg = _lockstep_transports(cfg)
        super().__init__(cfg, terrain=terrain, faults=faults, epoch_ns=epoch_ns, camera=camera)
        self.lockstep = lockstep
        self.interrupted: KeyboardInterrupt | None = None  # what ended serve_forever, if not its duration
        with contextlib.ExitStack() as undo:  # a taken port or bus: close what was opened, then refuse
            self.ft = NetFTEmulator(cfg.forcetorque, gauge=self.gauge)
            undo.callback(self.ft.close)
            self.bus = open_bus(cfg.drives.bus)
            undo.callback(self.bus.shutdown)
            if not lockstep:
                _refuse_a_second_twin(self.bus, cfg)
            undo.pop_all()
        self.drives = DriveNetwork(self.bus, cfg.drives, self.faults.can, drives=self.drive_models)
        self.tracker = NatNetEmulator(cfg.tracker, model=self.markers)

    def _exchange(self, t: float, q: np.ndarray, qd: np.ndarray) -> None:
        self.ft.poll_requests()
        self.tracker.poll_requests()
        self.drives.poll(t, q, qd)

    def _apply_faults(self) -> None:
        super()._apply_faults()
        self.ft.drop_probability = self.faults.ft_drop_probability

    def _emit_wrench(self, wrench: np.ndarray) -> None:
        self.ft.emit(wrench)

    def _emit_markers(self, t: float, markers: np.ndarray) -> None:
        self.tracker.emit(t, markers)

    def ft_delivery(self) -> tuple[int, int]:
        return self.ft.rdt_sequence, self.ft.sent

    # -- real-time --------------------------------------------------------------------------
    def serve_forever(self, duration_s: float | None = None) -> dict[str, float]:
        """Run paced to the wall clock until Ctrl-C (or `duration_s`); returns timing statistics."""
        dt = self.sim.timestep
        freeze_heap()
        start = time.monotonic()
        self.epoch_ns = time.time_ns()
        self._apply_faults()
        late = []
        i, dropped = 0, 0.0
        held = True  # until a master first enables a drive, the leg rests on its stand (a rig's leg is parked)
        try:
            while duration_s is None or i * dt < duration_s:
                held = held and not any(d.state == co.State.OPERATION_ENABLED for d in self._order)
                if held:
                    self._held_substep()
                else:
                    self._substep()
                i += 1
                delay = start + i * dt - time.monotonic()
                if delay > 0:
                    time.sleep(delay)
                    continue
                late.append(-delay)
                if -delay > MAX_LAG_S:  # starved of CPU: drop the lost time, as a real rig's world does not
                    start -= delay  # fast-forward the physics on stale commands to catch up with the clock
                    self.epoch_ns -= int(delay * 1e9)  # the devices' clock stays the wall clock
                    dropped += -delay
        except KeyboardInterrupt as exc:  # Ctrl-C, or SIGTERM as the command line raises it: stats first
            log.info("twin stopped by %s after %.1f s simulated", type(exc).__name__, i * dt)
            self.interrupted = exc
        return {"steps": float(i), "late_fraction": len(late) / max(i, 1),
                "p99_late_ms": float(np.percentile(late, 99) * 1e3) if late else 0.0, "dropped_s": dropped}

    def close(self) -> None:
        super().close()
        self.ft.close()
        self.tracker.close()
        self.bus.shutdown()


TWIN_CAN_GROUP = "239.74.163.1"  # administratively scoped (RFC 2365): never routed; on loopback here
MAX_LAG_S = 0.02  # behind the wall clock by more than this, the real-time twin skips ahead


def _lockstep_transports(cfg: RigConfig) -> RigConfig:
    """In-process twin: a private virtual CAN channel and free loopback ports, so runs never collide."""
    drives = cfg.drives.model_copy(update={"bus": cfg.drives.bus.model_copy(update={
        "interface": "virtual", "channel": f"footprobe-{uuid.uuid4().hex[:8]}"})})
    ft = cfg.forcetorque.model_copy(update={"host": "127.0.0.1", "port": free_udp_port(), "http_port": free_tcp_port()})
    tracker = cfg.tracker.model_copy(update={"host": "127.0.0.1", "port": free_udp_port(), "multicast_group": None,
                                             "server": "127.0.0.1" if cfg.tracker.server else None,
                                             "command_port": free_udp_port()})
    return cfg.model_copy(update={"drives": drives, "forcetorque": ft, "tracker": tracker})


def _refuse_a_second_twin(bus: can.BusABC, cfg: RigConfig, listen_s: float = 0.3) -> None:
    """Drives answering on this bus already (heartbeats every 0.1 s): another twin, or real drives, serve it.
    The F/T port catches a second twin on the same ports; this catches one that only shares the CAN group."""
    ids = {n.node_id for n in cfg.drives.nodes}
    deadline = time.monotonic() + listen_s
    while (left := deadline - time.monotonic()) > 0:
        msg = bus.recv(left)
        if msg is not None and (msg.arbitration_id & 0x780) == co.HEARTBEAT_BASE and (msg.arbitration_id & 0x7F) in ids:
            b = cfg.drives.bus
            raise OSError(f"drive {msg.arbitration_id & 0x7F} already answers on CAN {b.interface}:{b.channel} "
                          f"port {b.port}: another twin (or real drives) serves this bus; stop it or choose "
                          "[drives.bus] port")


def twin_transports(cfg: RigConfig) -> RigConfig:
    """A twin in its own process cannot use the in-process virtual CAN bus: it moves to udp_multicast on
    TWIN_CAN_GROUP, on loopback."""
    if cfg.drives.bus.interface != "virtual":
        return cfg
    bus = cfg.drives.bus.model_copy(update={"interface": "udp_multicast", "channel": TWIN_CAN_GROUP,
                                            "loopback": True})
    return cfg.model_copy(update={"drives": cfg.drives.model_copy(update={"bus": bus})})


def serve(cfg: RigConfig, duration_s: float | None = None) -> dict[str, float]:
    """Serve every device of `cfg` in real time until Ctrl-C or `duration_s`, printing the addresses first and
    the timing last. The twin serves emulated devices whatever mode the file is for: a hardware file's
    addresses are what a hardware-in-the-loop test wants it to serve."""
    cfg = twin_transports(cfg if cfg.mode == "twin" else cfg.with_mode("twin"))
    d, f, t = cfg.drives, cfg.forcetorque, cfg.tracker
    with VirtualRig(cfg, lockstep=False) as twin:
        print(f"twin: terrain {twin.terrain.name}, friction {cfg.sim.friction}, drives {[n.node_id for n in d.nodes]} "
              f"on {d.bus.interface}:{d.bus.channel} port {d.bus.port}; F/T RDT on {f.host}:{f.port}; "
              f"calibration on http://{f.host}:{f.http_port}; NatNet frames to {t.multicast_group or t.host}:{t.port}. "
              "Ctrl-C stops.", flush=True)
        stats = twin.serve_forever(duration_s)
    print(f"twin stopped: {stats['steps']:.0f} steps, {100 * stats['late_fraction']:.2f}% late, "
          f"p99 lateness {stats['p99_late_ms']:.3f} ms, {stats['dropped_s']:.3f} s dropped (starved)", flush=True)
    if twin.interrupted is not None:  # exit as every command does when interrupted: 130, or 143 for SIGTERM
        raise twin.interrupted
    return stats


def main(argv: list[str] | None = None) -> int:
    """`python -m rig.twin --rig RIG.toml [--duration S]`: the twin process that `rig.session.twin_process`
    starts (`footprobe twin` adds the command line's overrides and error lines)."""
    parser = argparse.ArgumentParser(prog="python -m rig.twin", description="the real-time twin")
    parser.add_argument("--rig", required=True, help="RIG.toml")
    parser.add_argument("--duration", type=float, help="stop after this many seconds (default: until Ctrl-C)")
    args = parser.parse_args(argv)
    headless_default()
    logging.basicConfig(level=logging.INFO, format="%(levelname)s %(name)s: %(message)s")
    signal.signal(signal.SIGINT, signal.default_int_handler)  # a background child inherits SIGINT ignored
    try:
        serve(RigConfig.load(args.rig), args.duration)
    except KeyboardInterrupt:
        return 128 + signal.SIGINT
    return 0


if __name__ == "__main__":
    sys.exit(main())
