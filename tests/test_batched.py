"""uwarm_control.batched: which controllers stack, and a stacked one's rows are the runs' own commands."""

from __future__ import annotations

import numpy as np
import pytest
from support import ROOT
from uwarm_control.base import BatchRefusedError
from uwarm_control.batched import alike, stack
from uwarm_control.controllers import make_controller
from uwarm_control.repeated_state import REPEAT_MOTION_RAD, repeat_rows, repeats
from uwarm_core.config import load_params

DT = 0.05


def _make(name: str, **keys: object):  # type: ignore[no-untyped-def]
    params = load_params([ROOT / "config" / "arm.yaml", ROOT / "config" / f"{name}.yaml"], "adrc_node")
    return make_controller(name, {**params, **keys}, DT)


def _pid(**keys: object):  # type: ignore[no-untyped-def]
    return _make("pid", **keys)


def test_alike_compares_values_not_identities() -> None:
    assert alike(_pid(), _pid())
    assert not alike(_pid(), _pid(**{"pid.kp": [90.0, 15.0]}))
    assert alike({"a": [np.zeros(2), 1.0]}, {"a": [np.zeros(2), 1.0]})
    assert not alike(np.zeros(2), np.zeros(3)) and not alike(1.0, 1)
    assert alike(float("nan"), float("nan"))
    assert not alike(object(), object())  # unknown kinds: by identity


def test_only_alike_controllers_of_a_law_that_stacks_stack() -> None:
    assert stack([_pid()]) is None  # one run needs no rows
    assert stack([_pid(), _pid(**{"pid.kd": [10.0, 2.0]})]) is None
    assert stack([_pid(), _pid()]).batch == 2
    assert stack([_make("adrc", rho=0.8), _make("adrc", rho=1.2)]).batch == 2  # rho: a row per run
    assert stack([_make("adrc"), _make("adrc", **{"eso.omega_o": [30.0, 40.0]})]) is None

    class Derived(type(_pid())):  # a law built on PID's without saying its own arithmetic takes rows
        pass

    derived = [_pid(), _pid()]
    for c in derived:
        c.__class__ = Derived
    assert stack(derived) is None


PAPER = {"eso.kind": "nonlinear", "law.kind": "fhan", "reference.mode": "td"}
CASES = {
    "pid": {},
    "pd_fl": {},
    "pid_fl": {},
    "csmc": {},
    "adrc": {},  # the loop's modelled delay (15 ms): inside a period
    "adrc-lag": {"loop.command_delay_s": 0.06},  # more than a period: the observer's input history lags
    "adrc-paper": PAPER,  # the paper's observer (kernel.fal_eso), fhan and the TD
}


@pytest.mark.parametrize("case", sorted(CASES))
def test_a_stacked_controllers_rows_are_each_runs_own_command_and_a_bad_row_is_refused(case: str) -> None:
    name = case.split("-")[0]
    rhos = (0.7, 1.0, 1.3) if name != "pid" else (1.0, 1.0, 1.0)
    runs = [_make(name, rho=rho, **CASES[case]) for rho in rhos]
    rows = stack(runs)
    assert rows is not None
    rng = np.random.default_rng(4)
    q0 = rng.normal(0.0, 0.3, (3, 2))
    rows.reset(q0)
    for c, q in zip(runs, q0, strict=True):
        c.reset(q)
    qd, dqd, ddqd = np.array([0.4, -0.2]), np.array([0.1, 0.0]), np.array([0.0, 0.3])
    last = np.zeros((3, 2))
    for k in range(60):  # large errors: the saturation, the slew and the conditional integration all act
        q, dq = q0 + rng.normal(0.0, 0.5, (3, 2)), rng.normal(0.0, 1.0, (3, 2))
        # the plant's report: the last command, or (rows 1 and 2, some periods) a clipped one: news to ADRC
        applied = last.copy()
        applied[1:] *= np.where(rng.random((2, 1)) < 0.5, 1.0, 0.5)
        got = rows.update(q, dq, qd, dqd, ddqd, applied=applied)
        want = np.array([c.update(qi, dqi, qd, dqd, ddqd, applied=a)
                         for c, qi, dqi, a in zip(runs, q, dq, applied, strict=True)])
        assert got.tolist() == want.tolist(), k
        last = got
    with pytest.raises(BatchRefusedError):
        rows.update(np.array([[np.nan, 0.0], [0.0, 0.0], [0.0, 0.0]]), np.zeros((3, 2)), qd, dqd, ddqd)


def test_repeat_rows_is_repeats_row_by_row() -> None:
    moving = REPEAT_MOTION_RAD / DT * 2.0
    q, dq = np.array([[0.1, 0.2], [0.1, 0.2], [0.3, 0.2]]), np.array([[moving, 0.0], [0.0, 0.0], [moving, 0.0]])
    last = (np.array([[0.1, 0.2], [0.1, 0.2], [0.3, 0.21]]), dq.copy())
    got = repeat_rows(q, dq, last, DT).tolist()
    assert got == [repeats(q[b].tolist(), dq[b].tolist(), (last[0][b].tolist(), last[1][b].tolist()), DT)
                   for b in range(3)] == [True, False, False]
