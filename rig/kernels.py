"""Compile every numba kernel footprobe runs into numba's cache: ``python -m rig.kernels`` (``make setup`` runs it).

numba compiles a kernel at its first call and caches the machine code beside its source (``__pycache__``). On a
2-core machine the first compile of the contact, kinematics, logging and sweep kernels takes tens of seconds, paid
by the first session, the first twin process and every test process that gets there first. Here it is paid once,
at setup; afterwards each process loads the cache in about 0.1 s."""

from __future__ import annotations

import time

import numpy as np

from contract.contact import compile_kernels, sweep_contacts
from rig.drives.base import _sound
from rig.forcetorque.config import ForceTorqueConfig
from rig.kinematics import LegKinematics
from rig.probe import _within
from rig.rig import load_kernels
from rig.sim.gauge import GaugeModel
from rig.sim.motor import DriveBank


def compile_all() -> None:
    compile_kernels()  # the simulator's contacts
    load_kernels(LegKinematics())  # the control tick's: kinematics, the controller's law, Kabsch, the rows' encoder
    DriveBank.compile()  # the simulated drives'
    _sound(np.zeros(1, np.int64), 0, np.zeros((3, 1), np.int64))  # the safety checks': the drives', the prober's
    _within(np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(0), 0.0)
    GaugeModel(ForceTorqueConfig()).sample(np.zeros(6))  # the simulated F/T's
    # the forward model's sweep (analysis.forward.forward_table), with the argument types it passes
    sweep_contacts(np.array([[[0.0, 0.0, 1.0]]]), np.array([[0.8]]), np.zeros(4), 5.0, 2.0)


if __name__ == "__main__":
    t0 = time.perf_counter()
    compile_all()
    print(f"numba kernels compiled or loaded from the cache in {time.perf_counter() - t0:.1f} s")
