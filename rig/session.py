"""Opening a rig for a session, by the config's mode - one call, and always closed safely:

- ``sim``: the in-process bench, its devices read and write MuJoCo directly (lock-step, or paced to the
  wall clock with ``realtime``);
- ``twin``: the wire-level twin in-process (lock-step, on private transports), or with ``realtime`` a
  ``footprobe twin`` in another process, reached on the configured transports;
- ``hardware``: the protocol clients on the configured transports, unchanged, on the wall clock. Nothing
  is simulated and no address is rewritten.
"""

from __future__ import annotations

import contextlib
import logging
import signal
import subprocess
import sys
import time
from collections.abc import Iterator
from pathlib import Path

from pydantic import ValidationError

from contract.configfile import describe
from contract.errors import ConfigError
from contract.terrain import Terrain, load_terrain
from contract.viewer import die_with_parent
from logformat.writer import Recorder
from rig.clock import LockstepClock, WallClock, freeze_heap
from rig.config import RigConfig, SimConfig
from rig.kinds import SIMULATED_DEPTH
from rig.registry import make_camera, make_devices
from rig.rig import Rig
from rig.sim.bench import Faults, SimBench
from rig.sim.world import Simulation

log = logging.getLogger(__name__)


def apply_overrides(cfg: RigConfig, *, friction: float | None = None, seed: int | None = None,
                    terrain: str | None = None) -> RigConfig:
    """The command-line overrides every virtual-rig command takes (--friction, --seed, --terrain)."""
    updates = {k: v for k, v in (("friction", friction), ("seed", seed), ("terrain", terrain)) if v is not None}
    try:  # model_copy(update=...) would not validate: --friction -1 must fail here, not in the physics
        sim = SimConfig.model_validate(cfg.sim.model_dump() | updates)
    except ValidationError as exc:
        raise ConfigError("command line: " + describe(exc, prefix="sim.")) from None
    return cfg.model_copy(update={"sim": sim})


def attach_ground_truth(recorder: Recorder, terrain: Terrain) -> None:
    recorder.attach("terrain_ground_truth.npz", terrain.to_npz(), "application/x-npz")
    # one record per simulation (the incline runs one per angle): unique names, as readers key records by name
    recorder.add_metadata(recorder.unique_metadata_name("footprobe.terrain"), {
        "name": terrain.name, "cell_size_m": str(terrain.cell_size), "shape": f"{terrain.shape[0]}x{terrain.shape[1]}"})


def on_wall_clock(cfg: RigConfig, realtime: bool) -> bool:
    """Whether a session runs on the wall clock (hardware, a twin process, a paced simulation) rather than in
    simulated lock-step time: the clock, the heap freeze and the log's compression follow it."""
    return realtime or cfg.mode == "hardware"


@contextlib.contextmanager
def open_rig(cfg: RigConfig, recorder: Recorder | None = None, *, realtime: bool = False,
             faults: Faults | None = None, connect_timeout_s: float = 5.0,
             epoch_ns: int | None = None) -> Iterator[tuple[Rig, SimBench | None]]:
    """(rig, bench): bench is the in-process simulation (sim, or the lock-step twin), None when the devices
    are elsewhere (a twin process, hardware).

    On exit - normal, exception or Ctrl-C - the drives are disabled and every device closed.
    """
    with contextlib.ExitStack() as stack:
        bench, rig_cfg, scene = _simulation(cfg, stack, realtime, faults, epoch_ns)
        simulated = bench if bench is not None else scene  # what holds the terrain; hardware: nothing
        if recorder is not None and simulated is not None:
            attach_ground_truth(recorder, simulated.terrain)
        clock = LockstepClock(bench, paced=realtime) if bench is not None else WallClock()
        rig = Rig(rig_cfg, clock, make_devices(rig_cfg, bench, scene), recorder)
        stack.callback(rig.close)
        start = time.monotonic()
        rig.connect(connect_timeout_s)
        if on_wall_clock(cfg, realtime):
            freeze_heap()  # the wall clock runs on: no full garbage collection of the whole heap in the loop
        if recorder is not None:
            recorder.session_started = True
        log.info("%s rig connected in %.2f s", cfg.mode, time.monotonic() - start)
        yield rig, bench


def _simulation(cfg: RigConfig, stack: contextlib.ExitStack, realtime: bool, faults: Faults | None,
                epoch_ns: int | None) -> tuple[SimBench | None, RigConfig, Simulation | None]:
    """(bench, the config the devices use, a render-only scene for a depth camera whose twin runs elsewhere)."""
    if cfg.mode == "hardware":
        return None, cfg, None
    if cfg.mode == "sim":
        bench = stack.enter_context(SimBench(cfg, faults=faults, epoch_ns=epoch_ns, camera=make_camera))
        return bench, cfg, None
    if not realtime:
        from rig.twin import VirtualRig

        twin = stack.enter_context(VirtualRig(cfg, faults=faults, epoch_ns=epoch_ns, camera=make_camera))
        return twin, twin.config, None
    from rig.twin import twin_transports

    rig_cfg = twin_transports(cfg)
    return None, rig_cfg, _render_only_scene(rig_cfg) if cfg.depth.kind in SIMULATED_DEPTH else None


@contextlib.contextmanager
def twin_process(directory: Path, sim: dict[str, object] | None = None, duration_s: float = 600.0,
                 drives: dict[str, object] | None = None) -> Iterator[Path]:
    """The real-time twin (`python -m rig.twin`, what `footprobe twin` runs) in a child process on free
    loopback ports; yields the RIG.toml to connect with. `sim`, `drives`: settings of those tables.

    The real-time counterpart of the in-process lock-step twin, for tests, benchmarks and scripts."""
    import tomlkit

    from rig.twin import free_tcp_port, free_udp_port

    can_port, ft_port, trk_port, http_port = free_udp_port(), free_udp_port(), free_udp_port(), free_tcp_port()
    toml = Path(directory) / "twin.toml"
    # a twin process on shared cores lags the wall clock at times: the drives forgive a late heartbeat
    drive_table = {"heartbeat_timeout_s": 2.0, **(drives or {}),
                   "bus": {"interface": "udp_multicast", "channel": "239.74.163.2", "port": can_port}}
    doc: dict[str, object] = {"mode": "twin", "drives": drive_table,
                              "forcetorque": {"port": ft_port, "http_port": http_port}, "tracker": {"port": trk_port}}
    if sim:
        doc["sim"] = sim
    toml.write_text(tomlkit.dumps(doc))
    proc = subprocess.Popen([sys.executable, "-m", "rig.twin", "--rig", str(toml), "--duration", str(duration_s)],
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, preexec_fn=die_with_parent)
    try:
        assert proc.stdout is not None
        while "twin:" not in (line := proc.stdout.readline()):
            if not line:
                raise RuntimeError(f"the twin process exited ({proc.wait()})")
        yield toml
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            proc.communicate(timeout=30)
        except subprocess.TimeoutExpired:
            proc.kill()


def _render_only_scene(cfg: RigConfig) -> Simulation:
    """What the twin's depth camera sees when the twin runs elsewhere: the terrain is static and built from the
    same config and seed, so a local render-only copy of the scene sees exactly what the twin would."""
    s = cfg.sim
    return Simulation(load_terrain(s.terrain, s.terrain_size_m, seed=s.seed), s, cfg.depth)
