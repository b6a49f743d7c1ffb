"""ese-toolkit: Error Spectrum Ensembles for Monte Carlo light transport.

Measures how light-transport algorithms converge and where in the image and in
frequency their error lives, from a reference and many short independent
renders (the proxy algorithm).

References
----------
.. [1] A. Celarek, W. Jakob, M. Wimmer, J. Lehtinen. Quantifying the Error of
   Light Transport Algorithms. Computer Graphics Forum 38(4), EGSR 2019.
"""

from __future__ import annotations

__version__ = "0.4.0"

__all__ = ["__version__", "analyze", "load", "Analysis", "Interval", "check", "compare", "convergence", "Convergence", "ReadSpec"]


def __getattr__(name: str):
    # Keep ``import ese_toolkit`` light: the pipeline loads on first use.
    if name in ("analyze", "load", "Analysis"):
        from . import analysis

        return getattr(analysis, name)
    if name == "Interval":
        from .stats import Interval

        return Interval
    if name in ("convergence", "Convergence"):
        from . import rates

        return getattr(rates, name)
    if name == "ReadSpec":
        from .spec import ReadSpec

        return ReadSpec
    if name in ("check", "compare"):
        from . import gates

        return getattr(gates, name)
    raise AttributeError(f"module 'ese_toolkit' has no attribute {name!r}")
