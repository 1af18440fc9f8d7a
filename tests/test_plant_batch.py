"""PlantBatch: B plants stepped as one equal each plant stepped alone, to the bit."""

from __future__ import annotations

import math

import numpy as np
import pytest
from support import ROOT
from uwarm_lab.offline import sim_params
from uwarm_lab.robustness import sample_variations, sim_overrides
from uwarm_sim.plant import make_plant
from uwarm_sim.plant_batch import PlantBatch

CONFIG = ROOT / "config"

PERIOD_STEPS = 50  # 20 Hz at 1 ms
# Delays across the cases the queue has: none, inside the period, a whole period, more than one
DELAYS = (0.0, 0.007, 0.05, 0.063, 0.1)


def _plants(scenario: str = "paper_disturbance", n: int = len(DELAYS), delays=DELAYS) -> list:
    nominal = sim_params(CONFIG, scenario)
    plants = []
    for i, v in enumerate(sample_variations(n, 3, 1e-3)):
        v = {**v, "command_delay_s": delays[i]}
        plants.append(make_plant({**nominal, **sim_overrides(v, nominal), "seed": i,
                                  "initial_position": [0.2 + 0.1 * i, -0.3]}))
    return plants


def _law(q: np.ndarray, dq: np.ndarray, k: int) -> np.ndarray:
    """A stiff PD toward a moving target, so the limits, the delay and the friction all act."""
    target = np.array([0.5 * math.sin(0.3 * k), 0.4 * math.cos(0.2 * k)])
    return 120.0 * (target - q) - 8.0 * dq


@pytest.mark.parametrize("delays", [DELAYS, (0.005,), (0.05, 0.0)], ids=["mixed", "one-inside", "whole-period"])
def test_a_batch_measures_and_moves_as_each_plant_alone_to_the_bit(delays: tuple[float, ...]) -> None:
    alone, together = _plants(n=len(delays), delays=delays), _plants(n=len(delays), delays=delays)
    batch = PlantBatch(together, PERIOD_STEPS)
    for k in range(240):  # 12 s: past Eq. 19's onset at 10 s
        qb, dqb = batch.measure()
        applied_b = batch.applied_torque
        cmds = []
        for b, p in enumerate(alone):
            q, dq = p.measure()
            assert q.tolist() == qb[b].tolist() and dq.tolist() == dqb[b].tolist(), (k, b)
            assert p.applied_torque.tolist() == applied_b[b].tolist(), (k, b)
            cmds.append(_law(q, dq, k))
            p.step(cmds[-1], PERIOD_STEPS * 1e-3)
        batch.step(np.array(cmds))
    for b, p in enumerate(alone):
        assert batch.x[b].tolist() == [*p.q.tolist(), *p.dq.tolist()]
    assert batch.alive.all() and not any(batch.failed)
    # Some joint ran above its continuous torque long enough to be warned of, and the batch says the same
    assert any(p.overload_warnings for p in alone) or len(delays) < len(DELAYS)
    assert batch.overload_warnings == [p.overload_warnings for p in alone]


def test_the_disturbance_is_sampled_once_when_shared_and_per_plant_when_noisy() -> None:
    shared = PlantBatch(_plants(n=2, delays=(0.0, 0.01)), PERIOD_STEPS)
    assert shared._stage_disturbance().shape[0] == 1
    noisy = [make_plant({**sim_params(CONFIG, "paper_nominal"), "disturbance.noise.power": [0.1, 0.1], "seed": s})
             for s in (1, 2)]
    assert PlantBatch(noisy, PERIOD_STEPS)._stage_disturbance().shape[0] == 2


def test_a_plant_that_blows_up_or_is_given_nan_fails_alone_as_it_would_alone() -> None:
    alone, together = _plants(n=3, delays=(0.0, 0.01, 0.02)), _plants(n=3, delays=(0.0, 0.01, 0.02))
    batch = PlantBatch(together, PERIOD_STEPS)
    batch.x[0, 3] = math.inf  # its next state cannot be finite
    alone[0]._x[3] = math.inf
    cmds = np.array([[1.0, 1.0], [math.nan, 0.0], [2.0, -1.0]])
    batch.step(cmds)
    with pytest.raises(FloatingPointError) as blown:
        alone[0].step(cmds[0], PERIOD_STEPS * 1e-3)
    with pytest.raises(ValueError) as refused:
        alone[1].step(cmds[1], PERIOD_STEPS * 1e-3)
    alone[2].step(cmds[2], PERIOD_STEPS * 1e-3)
    assert batch.alive.tolist() == [False, False, True]
    assert str(batch.failed[0]) == str(blown.value) and isinstance(batch.failed[0], FloatingPointError)
    assert str(batch.failed[1]) == str(refused.value) and isinstance(batch.failed[1], ValueError)
    assert batch.x[2].tolist() == [*alone[2].q.tolist(), *alone[2].dq.tolist()]
    batch.step(cmds)  # the failed ones stay as they were; the live one goes on
    alone[2].step(cmds[2], PERIOD_STEPS * 1e-3)
    assert batch.x[2].tolist() == [*alone[2].q.tolist(), *alone[2].dq.tolist()]


def test_a_batch_refuses_plants_it_cannot_step_as_one() -> None:
    p = _plants(n=2, delays=(0.0, 0.0))
    p[1].step(np.zeros(2), 0.05)
    with pytest.raises(ValueError, match="start unstepped"):
        PlantBatch(p, PERIOD_STEPS)
