"""``formcli compare``: the reference solver judged on its own answers.

Every column of the same-QP table is measured against the reference's answer ``x_ref``, so a
reference that answers a QP less accurately than a compared solver makes that solver look
off by the reference's own error (OSQP on MPC QPs of cond(W) 1e9-1e11: dual residuals of
5.8e-2 that its relative test lets through, answers 6.6e-2 from DAQP's, while the SDN is
within 2.6e-8 of DAQP). So the reference's answer on every QP is judged by the very
residuals the table shows for the solvers (``formcli.solvers.problem``: primal residual,
dual residual, duality gap, computed from its ``x`` and ``z``, not taken from its own
claim), and compared QP by QP with each solver's.

**Less accurate, on one QP.** Answer ``a`` is less accurate than answer ``b`` when one of
``a``'s three residuals is above its floor and above ``ACCURACY_FACTOR`` times ``b``'s same
residual, while none of ``b``'s is so against ``a``'s. Each residual is compared only with
the same residual of the same QP (same units). The floor keeps rounding from counting: it is
``ACCURACY`` (absolute, in the residual's units) or ``ROUNDING`` times the magnitude the
residual is made of (``formcli.solvers.reference.kkt_scales``: ``||W x||_inf`` and the like,
1e7 on MPC QPs of cond(W) 1e11, where a dual residual of 1e-6 is float rounding),
whichever is larger.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from typing import Any, NamedTuple

import numpy as np

from formcli.errors import counted
from formcli.solvers import QP, Result, dual_residual, duality_gap, primal_residual
from formcli.solvers.reference import kkt_scales

#: Residuals at or below this (absolute, each in its own units: row units, cost per
#: variable unit, cost units) never make an answer the less accurate one.
ACCURACY = 1e-6
#: Residuals at or below this times their magnitude (``kkt_scales``) are float rounding.
ROUNDING = 1e-12
#: How many times another answer's same residual a residual must be to count as worse.
ACCURACY_FACTOR = 10.0

_UNUSABLE = (math.inf, math.inf, math.inf)


class Residuals(NamedTuple):
    """The residuals of one answer on one QP and the floors below which they are rounding.

    Attributes
    ----------
    values : tuple of float
        ``(primal_residual, dual_residual, duality_gap)``: row units, cost per variable
        unit, cost units; inf for an answer that is not finite.
    floors : tuple of float
        Per residual, ``max(ACCURACY, ROUNDING * scale)``.
    finite : bool
        Whether the answer's ``x`` and ``z`` were finite and of the QP's shapes.
    """

    values: tuple[float, float, float]
    floors: tuple[float, float, float]
    finite: bool = True


def residuals(qp: QP, result: Result) -> Residuals:
    """The three residuals of ``result``'s ``x`` and ``z`` on ``qp`` and their floors (inf
    residuals if ``x`` or ``z`` is not finite or has the wrong shape)."""
    x, z = np.asarray(result.x, dtype=float), np.asarray(result.z, dtype=float)
    if x.shape != (qp.n,) or z.shape != (qp.p,):
        return Residuals(_UNUSABLE, (ACCURACY,) * 3, False)
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(z))):
        return Residuals(_UNUSABLE, (ACCURACY,) * 3, False)
    values = (primal_residual(qp, x), dual_residual(qp, x, z), duality_gap(qp, x, z))
    p, d, g = (max(ACCURACY, ROUNDING * scale) for scale in kkt_scales(qp, x, z))
    return Residuals(values, (p, d, g))


def less_accurate(a: Residuals, b: Residuals) -> bool:
    """Whether the answer with residuals ``a`` is less accurate than that with ``b`` on the
    same QP (see the module docstring)."""
    return _worse(a, b) and not _worse(b, a)


def _worse(a: Residuals, b: Residuals) -> bool:
    pairs = zip(a.values, a.floors, b.values, strict=True)
    return any(ra > floor and ra > ACCURACY_FACTOR * rb for ra, floor, rb in pairs)


@dataclass
class ReferenceTally:
    """The reference's own answers on the same QPs, and how often each solver did better.

    Attributes
    ----------
    name : str
        The reference solver.
    options : dict
        The options it runs with (its backend's defaults merged in, where it has them).
    less_accurate_than : dict
        Solver name -> QPs on which the reference's answer was less accurate than it.
    """

    name: str
    options: dict[str, Any] = field(default_factory=dict)
    qps: int = 0
    not_converged: int = 0
    max_primal_residual: float = 0.0
    max_dual_residual: float = 0.0
    max_duality_gap: float = 0.0
    beyond_accuracy: int = 0
    less_accurate_than: dict[str, int] = field(default_factory=dict)

    def add(self, qp: QP, reference: Result) -> Residuals:
        """Count the reference's answer on one QP; returns its residuals."""
        found = residuals(qp, reference)
        primal, dual, gap = found.values
        self.qps += 1
        self.not_converged += not reference.converged
        self.max_primal_residual = max(self.max_primal_residual, primal)
        self.max_dual_residual = max(self.max_dual_residual, dual)
        self.max_duality_gap = max(self.max_duality_gap, gap)
        pairs = zip(found.values, found.floors, strict=True)
        self.beyond_accuracy += any(not value <= floor for value, floor in pairs)
        return found

    def judge(self, name: str, reference: Residuals, solver: Residuals) -> None:
        """Count one QP of solver ``name`` against the reference's answer on it."""
        count = self.less_accurate_than.get(name, 0)
        self.less_accurate_than[name] = count + less_accurate(reference, solver)

    def summary(self) -> dict[str, Any]:
        """The JSON block ``reference_accuracy``."""
        return {
            "solver": self.name,
            "options": _jsonable(self.options),
            "qps": self.qps,
            "not_converged": self.not_converged,
            "max_primal_residual": self.max_primal_residual,
            "max_dual_residual": self.max_dual_residual,
            "max_duality_gap": self.max_duality_gap,
            "accuracy": ACCURACY,
            "rounding": ROUNDING,
            "accuracy_factor": ACCURACY_FACTOR,
            "qps_beyond_accuracy": self.beyond_accuracy,
            "less_accurate_than": dict(self.less_accurate_than),
        }


def reference_note(block: dict[str, Any], fmt: Any) -> str:
    """The line under the same-QP table that judges the reference (``block``: what
    ``ReferenceTally.summary`` returns; ``fmt``: the table's number format)."""
    name, qps = block["solver"], block["qps"]
    options = ", ".join(
        f"{k}={v:g}" if _number(v) else f"{k}={v}" for k, v in block["options"].items()
    )
    text = (
        f"reference {name}" + (f" ({options})" if options else "") + ", judged by the same "
        f"residuals on its own answers: not converged {block['not_converged']} of "
        f"{counted(qps, 'QP')}, "
        f"residuals beyond rounding on {block['qps_beyond_accuracy']}; worst primal res. "
        f"{fmt(block['max_primal_residual'])}, dual res. {fmt(block['max_dual_residual'])}, "
        f"duality gap {fmt(block['max_duality_gap'])}"
    )
    worse = {s: n for s, n in block["less_accurate_than"].items() if n}
    if not worse:
        return text + "; less accurate than no solver on any QP."
    counts = ", ".join(f"{s}'s on {n}" for s, n in worse.items())
    text = (
        f"{text}. Its answer was LESS ACCURATE than {counts} of the {counted(qps, 'QP')} (a "
        "residual "
        f"over {block['accuracy_factor']:g}x the solver's and beyond rounding, none of the "
        f"solver's so): on those QPs the differences from the reference (max |x-x_ref|, obj. "
        f"gap) include {name}'s own error"
    )
    others = {s: n for s, n in worse.items() if s != name}  # (a second instance of itself)
    if others:
        text += f"; for a more accurate reference try --reference {max(others, key=others.get)}"
    return text + "."


def _number(value: Any) -> bool:
    return isinstance(value, int | float) and not isinstance(value, bool)


def _jsonable(options: dict[str, Any]) -> dict[str, Any]:
    """``options`` with values JSON cannot hold written as their ``repr``."""
    out: dict[str, Any] = {}
    for key, value in options.items():
        ok = value is None or isinstance(value, bool | int | float | str)
        out[str(key)] = value if ok else repr(value)
    return out
