"""Compile every numba kernel footprobe runs into numba's cache: ``python -m rig.kernels`` (``make setup`` runs it).

numba compiles a kernel at its first call and caches the machine code beside its source (``__pycache__``). On a
2-core machine the first compile of the contact, kinematics, logging, log reading and sweep kernels takes tens of
seconds, paid by the first session, the first twin process and every test process that gets there first. Here it
is paid once, at setup; afterwards each process loads the cache in about 0.1 s. numba compiles on one thread, so
the two halves (the contacts, the sweep and the log reader's: 13 s cold; the control tick's: 11 s) compile in two
processes where there are two cores."""

from __future__ import annotations

import os
import subprocess
import sys
import time

import numpy as np

from contract.contact import compile_kernels, sweep_contacts
from contract.viewer import die_with_parent
from logformat.columns import compile_kernels as compile_columns


def compile_contacts() -> None:
    compile_kernels()  # the simulator's contacts
    # the forward model's sweep (analysis.forward.forward_table), with the argument types it passes
    sweep_contacts(np.array([[[0.0, 0.0, 1.0]]]), np.array([[0.8]]), np.zeros(4), 5.0, 2.0)
    compile_columns()  # the logs' column decoder (Log.series)


def compile_tick() -> None:
    # imported here: the contacts' process needs none of the device stack
    from rig.drives.base import _sound
    from rig.forcetorque.config import ForceTorqueConfig
    from rig.kinematics import LegKinematics
    from rig.probe import _within
    from rig.rig import load_kernels
    from rig.sim.gauge import GaugeModel
    from rig.sim.motor import DriveBank

    load_kernels(LegKinematics())  # the control tick's: kinematics, the controller's law, Kabsch, the rows' encoder
    DriveBank.compile()  # the simulated drives'
    _sound(np.zeros(1, np.int64), 0, np.zeros((3, 1), np.int64))  # the safety checks': the drives', the prober's
    _within(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(0), 0.0)
    GaugeModel(ForceTorqueConfig()).sample(np.zeros(6))  # the simulated F/T's


def compile_all(parallel: bool | None = None) -> None:
    """Every kernel; the contacts in a second process when `parallel` (default: more than one core)."""
    if not (parallel if parallel is not None else (os.cpu_count() or 1) > 1):
        compile_contacts()
        compile_tick()
        return
    child = subprocess.Popen([sys.executable, "-c", "from rig.kernels import compile_contacts; compile_contacts()"],
                             preexec_fn=die_with_parent)
    try:
        compile_tick()
    except BaseException:
        child.kill()
        raise
    finally:
        code = child.wait()
    if code != 0:
        raise RuntimeError(f"compiling the contact kernels failed (exit {code})")


if __name__ == "__main__":
    t0 = time.perf_counter()
    compile_all()
    print(f"numba kernels compiled or loaded from the cache in {time.perf_counter() - t0:.1f} s")
