"""Which reference answers a joint state: matching by stamp, for the control loop (uwarm_control.loop_runner).

Pure (no ROS). ``reference_sync`` chooses how:

- ``exact`` waits for the reference with the state's stamp (sim graphs, one clock stamps both);
- ``latest`` takes the newest reference not after the state and extrapolates it to the state's
  stamp with its velocity and acceleration (the rig, separate clocks).

A state without its reference waits, pending (the loop's part).
"""

from __future__ import annotations

from collections import OrderedDict

import numpy as np

Reference = tuple[np.ndarray, np.ndarray, np.ndarray]  # qd, dqd, ddqd in the loop's joint order
SYNCS = ("exact", "latest")
MAX_REFERENCES = 64  # references kept for matching (3 s at 20 Hz)


class References:
    """The last ``MAX_REFERENCES`` reference samples by stamp [ns], and the one a state's stamp gets."""

    def __init__(self, sync: str) -> None:
        self.sync = sync
        self._by_stamp: OrderedDict[int, Reference] = OrderedDict()

    def __len__(self) -> int:
        return len(self._by_stamp)

    def add(self, stamp_ns: int, ref: Reference) -> None:
        self._by_stamp[stamp_ns] = ref
        while len(self._by_stamp) > MAX_REFERENCES:
            self._by_stamp.popitem(last=False)

    def clear(self) -> None:
        self._by_stamp.clear()

    def match(self, stamp: int) -> Reference | None:
        """The reference for a state stamped ``stamp`` [ns], or None while it has not arrived."""
        if self.sync == "exact":
            return self._by_stamp.get(stamp)
        older = [s for s in self._by_stamp if s <= stamp]
        if not older:
            return None
        s = max(older)
        qd, dqd, ddqd = self._by_stamp[s]
        h = (stamp - s) / 1e9
        return qd + dqd * h + 0.5 * ddqd * h * h, dqd + ddqd * h, ddqd
