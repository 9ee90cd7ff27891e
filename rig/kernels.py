"""Compile every numba kernel footprobe runs into numba's cache, and the analysis' bytecode: ``python -m rig.kernels``
(``make setup`` runs it).

numba compiles a kernel at its first call and caches the machine code beside its source (``__pycache__``). On a
2-core machine the first compile of the contact, kinematics, logging, log reading and sweep kernels takes tens of
seconds, paid by the first session, the first twin process and every test process that gets there first. Here it
is paid once, at setup; afterwards each process loads the cache in about 0.1 s. numba compiles on one thread, so
three parts compile in processes of their own where there are two cores: the contacts and the sweep (11 s cold
here), the control tick's (12 s), and the log reader's (4 s) with the bytecode of the modules the analysis imports
(uv compiles none at install; 4 s), so that the demo's two processes do not both compile it at first import."""

from __future__ import annotations

import importlib
import os
import subprocess
import sys
import time

import numpy as np

from contract.contact import Surface, capacity, compile_kernels, sweep_contacts
from contract.viewer import die_with_parent
from logformat.columns import compile_kernels as compile_columns


def compile_contacts() -> None:
    compile_kernels()  # the simulator's contacts
    # the forward model's: where the ball rests on a DEM, what several contacts bear (analysis.forward), the sweep
    # (forward_table), with the argument types they pass
    Surface(np.zeros((8, 8)), 1e-3, 0.0, 0.0, 0.02, max_reach=0.005).contacts(np.array([4e-3, 4e-3, 0.02]), 1e-3)
    capacity(np.array([[[0.0, 0.0, 1.0], [0.0, 0.6, 0.8]]]), 0.8, np.zeros(4))
    sweep_contacts(np.array([[[0.0, 0.0, 1.0]]]), np.array([[0.8]]), np.zeros(4), 5.0, 2.0)


# what the analysis, the demo and the viewers import: their bytecode is compiled here (uv installs none), once,
# not by the demo's two processes both at their first import
ANALYSIS_MODULES = ("footprobe.cli", "footprobe.demo", "footprobe.explore", "analysis.labels", "analysis.dem",
                    "analysis.predict", "analysis.replay", "analysis.study", "analysis.candidates", "matplotlib.pyplot")


def compile_reader() -> None:
    compile_columns()  # the logs' column decoder (Log.series)
    for name in ANALYSIS_MODULES:
        importlib.import_module(name)


def compile_tick() -> None:
    # imported here: the contacts' process needs none of the device stack
    from rig.drives.base import _sound
    from rig.drives.config import DrivesConfig
    from rig.drives.master import DriveChain
    from rig.forcetorque.config import ForceTorqueConfig
    from rig.kinematics import LegKinematics
    from rig.probe import _within
    from rig.rig import load_kernels
    from rig.sim.gauge import GaugeModel
    from rig.sim.motor import DriveBank

    load_kernels(LegKinematics())  # the control tick's: kinematics, the controller's law, Kabsch, the rows' encoder
    DriveBank.compile()  # the simulated drives'
    DriveChain(DrivesConfig())  # the CANopen master's TPDO decoder (twin and hardware modes)
    _sound(np.zeros(1, np.int64), 0, np.zeros((3, 1), np.int64))  # the safety checks': the drives', the prober's
    _within(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(0), 0.0)
    GaugeModel(ForceTorqueConfig()).sample(np.zeros(6))  # the simulated F/T's


def compile_all(parallel: bool | None = None) -> None:
    """Every kernel and the analysis' bytecode; the contacts and the reader each in a process of its own when
    `parallel` (default: more than one core)."""
    if not (parallel if parallel is not None else (os.cpu_count() or 1) > 1):
        compile_contacts()
        compile_reader()
        compile_tick()
        return
    children = {what: subprocess.Popen([sys.executable, "-c", f"from rig.kernels import {what}; {what}()"],
                                       preexec_fn=die_with_parent) for what in ("compile_contacts", "compile_reader")}
    try:
        compile_tick()
    except BaseException:
        for child in children.values():
            child.kill()
        raise
    finally:
        codes = {what: child.wait() for what, child in children.items()}
    failed = [what for what, code in codes.items() if code != 0]
    if failed:
        raise RuntimeError(f"{', '.join(failed)} failed (exit {', '.join(str(codes[w]) for w in failed)})")


if __name__ == "__main__":
    t0 = time.perf_counter()
    compile_all()
    print(f"numba kernels compiled or loaded from the cache in {time.perf_counter() - t0:.1f} s")
