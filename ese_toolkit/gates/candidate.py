"""``compare`` decodes the candidate once: its bias check's moments ride on its analysis.

When the candidate is a folder of renders whose reference is known before
anything is read (given, or found beside them), :meth:`CandidateBias.plan`
prepares its bias check (the files, the layout, the reference, the
``"gates"`` pass's settings: :func:`~.inputs.plan_renders`) and gives the
candidate's analysis a ``"gates"`` rider (:data:`GATES_RIDER`,
:class:`~ese_toolkit.analysis.stages.Riders`): every render the analysis'
error pass decodes is also folded into the gate's tile pyramid of moments
(:class:`~.accumulate.GateAccumulator`), on the analysis' workers, in chunk
order, with the chunk cache. After the analyses, :meth:`CandidateBias.result`
turns the merged moments into the check's render set
(:func:`~.inputs.renders_of`) and runs the staged bias test on them
(:func:`~.check.gather_check`, :func:`~.check.run_check`): the same
numbers as ``check(candidate, reference)``, without a second decode. A user
error of the check (too few renders, identical renders, ...) is raised
there, after the analyses, as when the check ran last.

:func:`analyze_with_check` does the same for one render folder: its
analysis and its bias check from one decode (``ese analyze --check``).
"""

from __future__ import annotations

from typing import Any

import numpy as np

from ..analysis.stages import Rider, Riders, register_rider
from ..errors import EseError

__all__ = ["GATES_RIDER", "CandidateBias", "analyze_with_check"]


def _start(state: Any) -> Any:
    from .accumulate import GateAccumulator

    return GateAccumulator(levels=state["gates_levels"], skewness=state["gates_skewness"], color=state["color"],
                           n_channels=state["gates_n_channels"], reference=state["gates_reference"],
                           reference_digest=state["gates_reference_digest"])


def _feed(acc: Any, item: Any, planes: tuple[np.ndarray, ...], t: Any, spp: Any, digest: str) -> None:
    """One decoded render into the gate's accumulators; one the gate leaves out (the reference, a channel count) is recorded as skipped."""
    from ..analysis.read import Skip

    try:
        acc.add(planes, index=item.index, name=item.name, digest=digest, time_s=t, spp=spp)
    except Skip as why:
        acc.skip(item.index, item.name, str(why))


#: The bias gate's moments fed by the analysis' error pass (``Riders({"gates": {...}})``; options: :meth:`CandidateBias.riders`).
GATES_RIDER = Rider("gates", _start, _feed, lambda acc, item, why: acc.skip(item.index, item.name, why), lambda acc: acc.finish())
register_rider("gates", GATES_RIDER)


def _known_reference(candidate: Any, reference: Any) -> Any:
    """The reference of a candidate render folder when it is known before anything is read, else ``None``."""
    from ..analysis import Analysis
    from ..io.discovery import discover_renders, is_pathlike
    from .sides import is_saved_analysis

    if isinstance(candidate, Analysis) or is_saved_analysis(candidate) or not is_pathlike(candidate):
        return None
    if reference is not None:
        return reference
    try:
        return discover_renders(candidate).reference
    except EseError:
        return None


class CandidateBias:
    """The candidate's bias check in two stages around its analysis: :meth:`plan` before, :meth:`result` after.

    ``candidate``, ``reference``: what is checked; ``check_opts``: the
    options of :func:`~.check.check` (``alpha`` and the read options);
    ``render_plan``: the render plan (:func:`~.inputs.plan_renders`) or
    ``None`` when preparing it failed with ``error`` (raised by :meth:`result`).
    """

    def __init__(self, candidate: Any, reference: Any, check_opts: dict[str, Any], render_plan: Any, error: EseError | None = None) -> None:
        self.candidate, self.reference, self.check_opts = candidate, reference, dict(check_opts)
        self.render_plan, self.error = render_plan, error
        self._riders: Riders | None = None

    @classmethod
    def plan(cls, candidate: Any, reference: Any, check_opts: dict[str, Any]) -> CandidateBias | None:
        """The check of a candidate render folder prepared before its analysis; ``None`` unless its reference is known now."""
        from .check import AUTO_LEVELS
        from .inputs import plan_renders

        ref = _known_reference(candidate, reference)
        if ref is None:
            return None
        read = {k: check_opts.get(k) for k in ("layer", "channels", "reference_layer", "reference_channels", "input_transfer", "crop")}
        try:
            got = plan_renders(candidate, ref, levels=AUTO_LEVELS, color=check_opts.get("color", "luminance"), **read)
        except EseError as exc:
            return cls(candidate, ref, check_opts, None, exc)
        return cls(candidate, ref, check_opts, got)

    def riders(self) -> Riders | None:
        """The ``"gates"`` rider for the candidate's analysis (``analyze(riders=)``); ``None`` when there is nothing to feed."""
        if self.render_plan is None:
            return None
        st = self.render_plan.state
        self._riders = Riders({"gates": {"levels": st["levels"], "skewness": st["skewness"], "n_channels": st["n_channels"],
                                         "reference": st["reference"], "reference_digest": st["reference_digest"]}})
        return self._riders

    def checks(self, source: Any, reference: Any) -> bool:
        """Whether this is the check of ``source`` against ``reference``."""
        return source is self.candidate and str(reference) == str(self.reference)

    def result(self) -> Any:
        """The :class:`~.result.CheckResult` from the moments that rode on the analysis (checked here if none did).

        The staged check (:func:`~.check.gather_check` of the rider's :class:`~.inputs.GateRenders`, then
        :func:`~.check.run_check` at ``alpha``): what ``check(candidate, reference, **check_opts)`` gives, bit for bit.
        """
        from .check import check, gather_check, run_check
        from .inputs import renders_of

        if self.error is not None:
            raise self.error
        total = None if self._riders is None else self._riders.results.get("gates")
        if total is None:  # the analysis fed no rider (it did not run, or failed): check on its own
            return check(self.candidate, self.reference, **self.check_opts)
        read = {k: v for k, v in self.check_opts.items() if k != "alpha"}
        return run_check(gather_check(renders_of(self.render_plan, total), self.reference, **read), alpha=self.check_opts["alpha"])


def analyze_with_check(renders: Any, reference: Any = None, *, alpha: float = 0.01, color: str = "luminance", layer: str | None = None,
                       channels: Any = None, reference_layer: str | None = None, reference_channels: Any = None,
                       input_transfer: str | None = None, crop: Any = None, **analyze_options: Any) -> tuple[Any, Any]:
    """``(Analysis, CheckResult)`` of a render folder from one decode: the bias check rides on the analysis.

    The same numbers as ``analyze(renders, reference, ...)`` and ``check(renders, reference, alpha=alpha, ...)``
    run one after the other (``analyze_options``: the other options of :func:`ese_toolkit.analysis.analyze`).

    Raises
    ------
    InputError
        No reference (given, or ``reference.exr`` beside the renders): the check needs one; what either raises.
    """
    from ..analysis import analyze
    from ..errors import InputError
    from ..spec import read_options

    read = read_options(None, color=color, layer=layer, channels=channels, reference_layer=reference_layer,
                        reference_channels=reference_channels, input_transfer=input_transfer, crop=crop)
    bias = CandidateBias.plan(renders, reference, {"alpha": alpha, **read})
    if bias is None:
        raise InputError("the bias check needs a reference: give one, or put reference.exr beside the renders")
    an = analyze(renders, reference, riders=bias.riders(), **read, **analyze_options)
    return an, bias.result()
