"""The paper's ADRC (Tang et al. 2023, Table 3): nonlinear ESO and fhan with the code defaults of
``AdrcConfig`` (the 20 Hz choices documented there), whatever the files say of the ADRC."""

from __future__ import annotations

from collections.abc import Mapping
from typing import Any, Self

from uwarm_core.params import ParamGroup

from .adrc import Adrc
from .adrc_config import ADRC


class PaperAdrc(Adrc):
    """``Adrc`` with the paper's gains and kinds: only ``rho``, the arm, the nominal friction and the
    loop's delay come from the parameters (the files' ADRC keys, tuned for ``adrc``, are dropped)."""

    name = "adrc_paper"
    BATCHABLE = True  # Adrc's arithmetic, other parameters
    PARAMS = ParamGroup("the paper's ADRC (uwarm_control.adrc_paper: Table 3, no keys of its own)", ())

    @classmethod
    def from_params(cls, params: Mapping[str, Any], model: Any, dt: float, n: int = 2) -> Self:
        paper = {k: v for k, v in params.items() if not k.startswith((*ADRC.prefixes, "reference."))}
        return super().from_params(paper, model, dt, n)
