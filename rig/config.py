"""Rig configuration: one pydantic model per device, one explicit mode for the whole rig, loaded from TOML.

    cfg = RigConfig.load("virtual")        # the built-in virtual rig: mode "sim" (in-process, fast)
    cfg = RigConfig.load("twin")           # the wire-level twin: CANopen, RDT and NatNet emulated from MuJoCo
    cfg = RigConfig.load("myrig.toml")     # a real rig: mode = "hardware"

The mode decides what runs; each device's ``kind`` names its implementation and defaults from the mode
(`rig.kinds` has the table). Each device's own config is beside it (`rig.drives.config`, `rig.forcetorque.config`,
`rig.tracker.config`, `rig.camera.config`); this module holds the rig's, the virtual rig's and the mode's rules.

A kind the mode cannot run (a simulated device in hardware mode, a protocol client in sim mode) or a
hardware address in sim mode is refused with one line naming the fields: a config never silently turns
into something else, and hardware mode never starts a simulation or rewrites an address.

Invalid files fail with field-level messages (``drives.nodes.0.gear_ratio: Input should be greater
than 0``), never with a traceback from deep inside a driver.
"""

from __future__ import annotations

from pathlib import Path

from pydantic import Field, model_validator

from contract.configfile import beside, load_toml
from contract.errors import ConfigError
from rig.camera.config import DepthConfig
from rig.configbase import ConfigModel
from rig.drives.config import DrivesConfig
from rig.forcetorque.config import ForceTorqueConfig
from rig.kinds import PROTOCOL_KINDS, REAL_DEPTH, SIMULATED_DEPTH, Mode
from rig.tracker.config import TrackerConfig


class SimConfig(ConfigModel):
    # physical ranges, checked before anything starts: a 1e-9 s step never finishes a probe, a friction of 1e308
    # turns the contact solver's numbers into NaN
    timestep_s: float = Field(0.001, ge=1e-4, le=0.002, description="physics step (0.1 to 2 ms)")
    collision_cell_m: float = Field(0.004, ge=5e-4, le=0.02, description="terrain resolution for contact (rendering: "
                                                                         "full)")
    friction: float = Field(0.8, gt=0, le=5.0, description="Coulomb friction coefficient foot/terrain (rubber on "
                                                           "anything is below 2)")
    terrain: str = Field("flat", description="flat, incline:<deg>, blocks, natural or FILE.npz")
    terrain_size_m: float = Field(0.3, gt=0.05, le=1.0)
    seed: int = 0
    realtime: bool = False

    @model_validator(mode="after")
    def _terrain_is_known(self) -> SimConfig:
        from contract.terrain import parse_terrain

        try:  # a bad terrain fails with the config, before any output
            parse_terrain(self.terrain, self.terrain_size_m)
        except ValueError as exc:
            raise ValueError(f"terrain {self.terrain!r}: {exc}") from None
        return self
_LOOPBACK = ("127.0.0.1", "localhost", "::1")


class RigConfig(ConfigModel):
    name: str = "virtual"
    mode: Mode = Field("sim", description="hardware: real devices only; twin: MuJoCo behind the real protocols; "
                                          "sim: MuJoCo in-process, no wire")
    # factories, not shared instances: the validator below fills in each device's kind
    drives: DrivesConfig = Field(default_factory=DrivesConfig)
    forcetorque: ForceTorqueConfig = Field(default_factory=ForceTorqueConfig)
    tracker: TrackerConfig = Field(default_factory=TrackerConfig)
    depth: DepthConfig = Field(default_factory=DepthConfig)
    sim: SimConfig = Field(default_factory=SimConfig)

    @model_validator(mode="after")
    def _kinds_follow_the_mode(self) -> RigConfig:
        """Fill each device's kind from the mode; refuse what the mode cannot run, naming every field."""
        bad: list[str] = []
        for name, protocol in PROTOCOL_KINDS.items():
            dev = getattr(self, name)
            want = "sim" if self.mode == "sim" else protocol
            if dev.kind is None:
                dev.kind = want
            elif dev.kind != want:
                bad.append(f"{name}.kind = {dev.kind!r} (mode {self.mode!r} needs {want!r})")
        allowed = (*REAL_DEPTH, "none") if self.mode == "hardware" else (*SIMULATED_DEPTH, "none")
        if self.depth.kind is None:
            self.depth.kind = "none" if self.mode == "hardware" else "mujoco"
        elif self.depth.kind not in allowed:
            bad.append(f"depth.kind = {self.depth.kind!r} (mode {self.mode!r} takes {' or '.join(allowed)})")
        if self.mode == "sim":
            bad += self._hardware_addresses()
        if bad:
            hint = "; a real rig needs mode = \"hardware\"" if self.mode == "sim" else ""
            raise ValueError(f"mode {self.mode!r} cannot run: " + "; ".join(bad) + hint)
        return self

    def _hardware_addresses(self) -> list[str]:
        out = []
        if self.drives.bus.interface == "socketcan":
            out.append(f"drives.bus.interface = 'socketcan' (channel {self.drives.bus.channel!r}) is a hardware bus")
        for name, field in (("forcetorque", "host"), ("tracker", "host"), ("tracker", "server")):
            host = getattr(getattr(self, name), field)
            if host is not None and host not in _LOOPBACK:
                out.append(f"{name}.{field} = {host!r} is a hardware address")
        return out

    @property
    def virtual(self) -> bool:
        """True when nothing here touches hardware (twin or sim)."""
        return self.mode != "hardware"

    def files(self) -> list[Path]:
        """The files this configuration reads when a session runs: a terrain .npz, a RealSense recording, the
        drives' EDS files. No session output may be one of them."""
        named = [Path(self.sim.terrain)] if self.sim.terrain.endswith(".npz") else []
        named += [self.depth.bag] if self.depth.bag is not None else []
        return named + [n.eds for n in self.drives.nodes if n.eds is not None]

    def with_mode(self, mode: Mode) -> RigConfig:
        """The same rig in another mode, each device's kind chosen afresh from it."""
        data = self.model_dump()
        data["mode"] = mode
        for name in ("drives", "forcetorque", "tracker", "depth"):
            data[name]["kind"] = None
        return RigConfig.model_validate(data)

    @classmethod
    def load(cls, source: str | Path) -> RigConfig:
        """'virtual' (built in, sim mode), 'twin' (built in, twin mode) or a TOML file."""
        if str(source) in ("virtual", "sim"):
            return cls()
        if str(source) == "twin":
            return cls(mode="twin")
        path = Path(source)

        def terrain_beside(data: dict) -> None:
            sim = data.get("sim")
            if isinstance(sim, dict) and isinstance(sim.get("terrain"), str):
                sim["terrain"] = beside(path, sim["terrain"], (".npz",))

        cfg = load_toml(cls, path, prepare=terrain_beside, missing=f"no rig config {path} (use 'virtual' for the "
                        "built-in simulated rig, 'twin' for the wire-level twin)")
        for n in cfg.drives.nodes:  # an EDS path is relative to the file that names it
            if n.eds is not None:
                n.eds = n.eds if n.eds.is_absolute() else path.parent / n.eds
                if not n.eds.is_file():
                    raise ConfigError(f"{path}: drives.nodes ({n.joint}).eds: no file {n.eds}")
        bag = cfg.depth.bag
        if bag is not None:
            cfg.depth.bag = bag if bag.is_absolute() else path.parent / bag
            if not cfg.depth.bag.is_file():
                raise ConfigError(f"{path}: depth.bag: no file {cfg.depth.bag}")
        return cfg
