"""Compile the plant's physics into numba's on-disk cache, once, at set-up (scripts/setup.sh runs it).

On a fresh clone the cache is empty, and the first node that steps a plant (sim_node, virtual_hw_node)
compiles every kernel at its start-up: 4-11 s on this 2-core machine (docs/decisions.md), during which a HIL
driver's start-up grace runs out before its virtual box answers. Compiled here, every node loads
the kernels (~1 s, in its warm-up thread) instead. The cache is keyed by the kernel source's
mtime and size (numba), so an edit of uwarm_core/kernel.py makes set-up compile again.

    python -m uwarm_sim.precompile [CONFIG_DIR]
"""

from __future__ import annotations

import sys
import time
from collections.abc import Sequence
from pathlib import Path

import numpy as np
from uwarm_core.paths import config_dir

from uwarm_core import kernel

from .plant import make_plant, warm_up
from .plant_batch import PlantBatch
from .scenarios import sim_node_params

SCENARIO = "paper_disturbance"  # a disturbed scenario: its stage times are a kernel too


def main(argv: Sequence[str] | None = None) -> int:
    args = list(sys.argv[1:] if argv is None else argv)
    cfg = Path(args[0]) if args else config_dir()
    if not kernel.JIT:
        print("precompile: UWARM_SIM_JIT=0 or no numba: the physics runs as Python, nothing to compile")
        return 0
    t0 = time.monotonic()
    params = sim_node_params(cfg, SCENARIO)
    first = warm_up(make_plant(params))  # a node's warm-up: the same signatures
    first.start()
    first.join()
    # The offline studies' batch (uwarm_sim.plant_batch): its kernels' own signatures, a period of two plants
    batch = PlantBatch([make_plant(params), make_plant(params)], 1)
    batch.step(np.zeros((2, 2)))
    _ = batch.applied_torque
    # The paper's observer (uwarm_control.eso.Eso.step): its arrays' kinds as the controller passes them
    coef = np.tile([5e-3, 1e-4, 1e-6, 0.1, 0.1, 0.03], (2, 1))
    kernel.fal_eso(*(np.zeros(2) for _ in range(5)), coef, 0.0, -0.5, -0.75, 5e-3, 10)
    print(f"precompile: the plant's kernels compiled or loaded in {time.monotonic() - t0:.1f} s")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
