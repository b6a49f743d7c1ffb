"""The result layer every command's frozen result shares: ``to_dict``, ``messages``, ``exit_code``, ``save`` and JSON.

:class:`Result` is a mixin of the results of :func:`ese_toolkit.analyze`
(:class:`~ese_toolkit.analysis.Analysis`), :func:`ese_toolkit.gates.check`
(:class:`~ese_toolkit.gates.result.CheckResult`),
:func:`ese_toolkit.gates.compare` (:class:`~ese_toolkit.gates.compare.CompareResult`)
and :func:`ese_toolkit.rates.convergence` (:class:`~ese_toolkit.rates.result.Convergence`).
Each result says what it found in ``to_dict()`` (plain JSON values,
:func:`jsonable`) and ``messages`` (one line each, the verdict first), writes
its files with ``save(out_dir)``, and knows the exit code a CI job acts on,
:meth:`Result.exit_code`: the CLI only formats.

Exit codes (:data:`EXIT_CODES`): 0 done (passed), 1 failed (biased,
regression), 2 bad input (raised as :class:`~ese_toolkit.errors.InputError`,
turned into the code by the CLI), 3 inconclusive under the ``"fail"``
policy (:data:`INCONCLUSIVE_POLICIES`).
"""

from __future__ import annotations

import json
from os import PathLike
from pathlib import Path
from typing import Any, ClassVar

from ._json import jsonable
from ._validate import check_choice

__all__ = ["Result", "EXIT_CODES", "INCONCLUSIVE_POLICIES", "jsonable"]

#: What an inconclusive verdict exits with: ``"fail"`` (exit 3, the default) or ``"pass"`` (exit 0).
INCONCLUSIVE_POLICIES = ("fail", "pass")
#: Exit code -> its meaning, the same for every command.
EXIT_CODES: dict[int, str] = {0: "done (passed)", 1: "failed (biased, regression)", 2: "bad input", 3: "inconclusive (policy 'fail')"}


class Result:
    """Mixin of the frozen results (see the module docstring).

    A subclass defines ``to_dict()`` and ``save(out_dir, ...)``, has
    ``messages`` (a field or a property: a sequence of lines, the verdict
    first), and, when it is a gate, overrides :meth:`_gate_state`. Its JSON
    files are written by :meth:`write_json` (``json_ascii`` keeps each
    result's files byte for byte as they were: the analysis and the rates
    escape non-ASCII characters, the gates write them as they are).
    """

    __slots__ = ()
    #: ``json.dumps(ensure_ascii=)`` of this result's JSON files.
    json_ascii: ClassVar[bool] = False

    def to_dict(self) -> dict[str, Any]:
        """The result's numbers and words as plain JSON values."""
        raise NotImplementedError(f"{type(self).__name__} must define to_dict()")

    def save(self, out_dir: str | PathLike, **options: Any) -> Any:
        """Write the result's files into ``out_dir``."""
        raise NotImplementedError(f"{type(self).__name__} must define save()")

    def _gate_state(self) -> tuple[bool, bool]:
        """``(failed, inconclusive)`` of a gate; a result that is not a gate neither fails nor is inconclusive."""
        return False, False

    def _inconclusive_policy(self) -> str:
        """The policy the result was made with (a gate that records one overrides this); ``"fail"`` by default."""
        return "fail"

    def exit_code(self, *, inconclusive: str | None = None) -> int:
        """The exit code a CI job acts on (:data:`EXIT_CODES`): 1 failed, 3 inconclusive under the ``"fail"`` policy, else 0.

        ``inconclusive``: ``"fail"`` or ``"pass"`` (:data:`INCONCLUSIVE_POLICIES`);
        ``None``: the policy the result was made with (``"fail"`` unless it records another).

        Raises
        ------
        InputError
            An unknown policy.
        """
        policy = self._inconclusive_policy() if inconclusive is None else check_choice("inconclusive", inconclusive, INCONCLUSIVE_POLICIES)
        failed, undecided = self._gate_state()
        if failed:
            return 1
        return 3 if undecided and policy == "fail" else 0

    def to_json(self) -> str:
        """``to_dict()`` as the indented JSON text the result's files hold (non-finite numbers as ``null``)."""
        return self.json_text(self.to_dict())

    def json_text(self, data: Any) -> str:
        """``data`` as this result's JSON files write it: indented, ``json_ascii``, NaN and Inf as ``null``, one final newline."""
        return json.dumps(jsonable(data), indent=2, ensure_ascii=self.json_ascii) + "\n"

    def write_json(self, path: str | PathLike, data: Any = None) -> Path:
        """Write ``data`` (default ``to_dict()``) to ``path`` as :meth:`json_text`, making its folder; returns the path."""
        p = Path(path)
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(self.json_text(self.to_dict() if data is None else data))
        return p
