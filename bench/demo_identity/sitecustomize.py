"""For `compare.py` only: every simulated bench starts at one fixed epoch, so that two demo runs can be compared bit
for bit (the demo stamps simulated t = 0 with the wall clock). Put this folder first on PYTHONPATH; it patches
`rig.sim.bench.SimBench` as that module loads, in every process the demo starts."""

from __future__ import annotations

import importlib.abc
import importlib.util
import sys
from typing import Any

EPOCH_NS = 1_800_000_000_000_000_000


class _FixedEpoch(importlib.abc.MetaPathFinder):
    def find_spec(self, name: str, path: Any, target: Any = None) -> Any:
        if name != "rig.sim.bench":
            return None
        sys.meta_path.remove(self)
        try:
            spec = importlib.util.find_spec(name)
        finally:
            sys.meta_path.insert(0, self)
        run = spec.loader.exec_module

        def exec_module(module: Any) -> None:
            run(module)
            init = module.SimBench.__init__

            def fixed(self: Any, cfg: Any, *args: Any, epoch_ns: int | None = None, **kwargs: Any) -> None:
                init(self, cfg, *args, epoch_ns=epoch_ns or EPOCH_NS, **kwargs)

            module.SimBench.__init__ = fixed

        spec.loader.exec_module = exec_module
        return spec


sys.meta_path.insert(0, _FixedEpoch())
