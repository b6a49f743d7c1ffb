"""``ese.convergence``: how light-transport algorithms converge: rates with intervals, by band, self-convergence, and the proxy checked.

The stages live in their own modules: :mod:`.sets` (each render set as
per-render numbers and a budget), :mod:`.fit` (the weighted log-log fit of
``E[MSE] = C b^-beta`` and its bootstrap), :mod:`.proxy` (the proxy's
prediction from the smallest set checked against the larger ones),
:mod:`.selfconv` (``E[MSE_k] = b^2 + v/k`` from one folder, streaming),
:mod:`.result` (:class:`Convergence` and its files) and :mod:`.plots`.

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. CGF 38(4), EGSR 2019.
"""

from __future__ import annotations

from .api import convergence
from .fit import RATE_INTERVALS, RateFit, fit_rate, resample_sets, wls_line
from .proxy import ProxyRatio, proxy_check
from .result import BandRate, Convergence, SetResult, load_convergence
from .selfconv import MIN_RENDERS_SELF, SelfConvergence, SelfConvergenceAccumulator, bias_message
from .stream import self_convergence
from .sets import FREQUENCY_BANDS, band_powers

__all__ = [
    "convergence",
    "Convergence",
    "load_convergence",
    "SetResult",
    "BandRate",
    "SelfConvergence",
    "SelfConvergenceAccumulator",
    "self_convergence",
    "bias_message",
    "MIN_RENDERS_SELF",
    "ProxyRatio",
    "proxy_check",
    "fit_rate",
    "RateFit",
    "resample_sets",
    "wls_line",
    "RATE_INTERVALS",
    "FREQUENCY_BANDS",
    "band_powers",
]
