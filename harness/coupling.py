"""Iterative coupling of co-simulation macro steps with state rollback (docs/fmi.md, Iterative coupling).

Every macro step [t_k, t_k + h] is retaken from the participants' states saved at t_k until the
interface values at t_k + h agree. :class:`Participant` is what the scheme needs of a model,
:class:`FmuParticipant` an FMI 2.0 instance; :class:`CouplingMaster` a CosimMaster whose
``algorithm`` may be iterative.
"""
from __future__ import annotations

import math
import time as _time
import warnings
from dataclasses import dataclass, field, replace
from typing import Mapping, Protocol, Sequence

import numpy as np

from linkdamp.kinematics import quintic_hermite_derivatives

from .master import CosimMaster, _split, parse_connections

__all__ = ["CouplingError", "CouplingWarning", "CouplingOptions", "Participant",
           "CoupledStep", "FmuParticipant", "CouplingMaster", "METHODS", "StepReport", "INTERPOLATIONS",
           "hermite_derivatives", "quintic_derivatives", "rate_name"]

METHODS = ("fixed-point", "aitken", "iqn-ils", "newton")
ORDERINGS = ("gauss-seidel", "jacobi")
HOLDS = ("mean", "end")
PREDICTORS = ("constant", "linear")
FAILURE_MODES = ("refuse", "accept")
INTERPOLATIONS = ("linear", "hermite", "quintic")


class CouplingError(RuntimeError):
    """A macro step that did not converge (or whose evaluation failed) and was not taken: its start
    time [s], step [s], method, evaluations made and scaled residual after each."""

    def __init__(self, message: str, time: float, step: float, method: str, iterations: int,
                 residuals: Sequence[float]):
        self.time, self.step, self.method = time, step, method
        self.iterations, self.residuals = iterations, list(residuals)
        super().__init__(message)


class CouplingWarning(UserWarning):
    """A macro step accepted without convergence (on_failure="accept")."""


@dataclass(frozen=True)
class CouplingOptions:
    """Options of the iterated step (docs/fmi.md, Iterative coupling: what each does). nominal:
    "component.output" → scale [its unit]; step_means: output names that are means over the step
    ending at their reading (their targets hold the iterate's value over the step).

    interpolation: how an input that takes derivatives is handed its source's value over the step.
    "linear" (the default): the source's values at both points, linear in between (order-1 derivative).
    "hermite": for a source whose participant gives output derivatives (fmi2GetRealOutputDerivatives) and
    that steps before its target (Gauss–Seidel), the cubic Hermite through the source's value and first
    derivative at both points, handed as the derivatives of orders 1 to 3 at the step's start (the Taylor
    polynomial of that cubic); the derivative at the step's end is the iterate's. "quintic": the same with
    the quintic Hermite through the source's value and first and second derivatives at both points
    (derivatives of orders 1 to 5; the source gives output derivatives of order 2). point_values: step
    mean → its instantaneous companion ("linkage.crank_torque_mean" → "linkage.crank_torque"): before the
    derivatives of a source are read at the step's end, the inputs of that source fed by the step mean are
    set to the companion's iterate there (the derivative at the point from the instantaneous load, not
    the step's mean), then set back; the companions are coupling unknowns too. With "quintic" so is each
    companion's first time derivative (rate_name: "linkage.der(crank_torque)", read from its participant's
    output derivatives), set as the first derivative of those inputs while the source's derivatives are
    read (the second derivative at the point from the instantaneous load's rate)."""

    method: str = "iqn-ils"
    ordering: str = "gauss-seidel"
    tolerance: float = 1e-8
    max_iterations: int = 30
    on_failure: str = "refuse"
    relaxation: float | None = None
    reuse: int = 8
    max_columns: int = 20
    predictor: str = "linear"
    hold: str = "mean"
    fd_step: float = 1e-6
    jacobian_rate: float = 0.1
    nominal: Mapping[str, float] = field(default_factory=dict)
    step_means: tuple = ("crank_torque_mean",)
    interpolation: str = "linear"
    point_values: Mapping[str, str] = field(default_factory=dict)

    def __post_init__(self):
        for name, allowed in (("method", METHODS), ("ordering", ORDERINGS), ("on_failure", FAILURE_MODES),
                              ("predictor", PREDICTORS), ("hold", HOLDS), ("interpolation", INTERPOLATIONS)):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        checks = (("tolerance", self.tolerance > 0, "> 0"),
                  ("max_iterations", isinstance(self.max_iterations, int) and self.max_iterations >= 2, ">= 2 (an int)"),
                  ("relaxation", self.relaxation is None or 0 < self.relaxation <= 2, "in (0, 2] or None"),
                  ("reuse", isinstance(self.reuse, int) and self.reuse >= 0, ">= 0 (an int)"),
                  ("max_columns", isinstance(self.max_columns, int) and self.max_columns >= 1, ">= 1 (an int)"),
                  ("fd_step", self.fd_step > 0, "> 0"),
                  ("jacobian_rate", 0 < self.jacobian_rate < 1, "in (0, 1)"))
        for name, ok, text in checks:
            value = getattr(self, name)
            if not ok or (isinstance(value, float) and not math.isfinite(value)):
                raise ValueError(f"{name} must be {text}, got {value!r}")
        if self.relaxation is None:
            object.__setattr__(self, "relaxation", 1.0 if self.method == "fixed-point" else 0.5)
        if not (isinstance(self.step_means, tuple) and all(isinstance(m, str) for m in self.step_means)):
            raise ValueError(f"step_means must be a tuple of output names, got {self.step_means!r}")
        for k, v in self.nominal.items():
            if not (isinstance(v, (int, float)) and math.isfinite(v) and v > 0):
                raise ValueError(f"nominal[{k!r}] must be > 0, got {v!r}")


class Participant(Protocol):
    """What the iterated step needs from a coupled model (an FMU or a Python model): its component
    name, state tokens (get/set/free, as fmi2GetFMUstate), inputs at the step start with derivatives
    [unit/s] for those that interpolate, a step that raises on refusal, and its outputs."""

    name: str

    def can_interpolate(self, input_name: str) -> bool: ...
    def get_state(self): ...
    def set_state(self, state) -> None: ...
    def free_state(self, state) -> None: ...
    def set_inputs(self, values: Mapping[str, float], derivatives: Mapping[str, float]) -> None: ...
    def do_step(self, t: float, h: float) -> None: ...
    def get_outputs(self, names: Sequence[str]) -> list[float]: ...
    def can_give_derivatives(self, order: int = 1) -> bool: ...
    def get_output_derivatives(self, names: Sequence[str], order: int = 1) -> list[float]: ...


# --------------------------------------------------------------------------- the iterated step

@dataclass
class StepReport:
    """One accepted macro step: time t_k [s], evaluations, scaled residual history, converged, wall time [s]."""
    time: float
    iterations: int
    residuals: list
    converged: bool
    seconds: float


class CoupledStep:
    """The iterated macro step over participants {name: Participant} (stepping order ``order``) and
    connections ("a.y -> b.u" or pairs): :meth:`initialize` once the participants are initialized,
    then :meth:`step` per macro step; ``reports`` a StepReport per accepted step."""

    def __init__(self, participants: Mapping[str, Participant], connections, options: CouplingOptions | None = None,
                 order: Sequence[str] | None = None):
        self.participants = dict(participants)
        self.order = tuple(order) if order else tuple(self.participants)
        if sorted(self.order) != sorted(self.participants):
            raise ValueError(f"order must list each participant once, got {self.order}")
        self.options = options if options is not None else CouplingOptions()
        conns = [(c.source, c.target) for c in parse_connections(connections)]
        for s, t in conns:
            for q in (s, t):
                if _split(q)[0] not in self.participants:
                    raise ValueError(f"connection {s} -> {t}: no participant {_split(q)[0]!r}")
        self.connections = tuple(conns)
        self.sources = tuple(dict.fromkeys(s for s, _ in conns))
        rank = {n: i for i, n in enumerate(self.order)}
        if self.options.ordering == "jacobi":
            unknown = set(self.sources)
        else:
            unknown = {s for s, t in conns if rank[_split(t)[0]] <= rank[_split(s)[0]]}
        self.unknowns = tuple(s for s in self.sources if s in unknown)
        if not self.unknowns:
            raise ValueError("no coupling unknowns: the connections form no loop (use the explicit master)")
        # interpolation "hermite" / "quintic": (source, target input) pairs and the step means' companions
        interp = self.options.interpolation
        self.quintic = interp == "quintic"
        self.hermite: dict[str, list[str]] = {}   # target component -> its inputs' sources handed as a polynomial
        self.companions: dict[str, list[tuple[str, str]]] = {}   # source component -> [(its input, companion)]
        self._derivative_outputs: dict[str, list[str]] = {}   # source component -> its outputs handed so
        self._rates_of: dict[str, list[str]] = {n: [] for n in self.order}   # component -> outputs whose rate is read
        if interp != "linear":
            for s, t in conns:
                src_n, tgt_n = _split(s)[0], _split(t)[0]
                if (_split(s)[1] in self.options.step_means
                        or not self.participants[tgt_n].can_interpolate(_split(t)[1])):
                    continue
                if not self.participants[src_n].can_give_derivatives(2 if self.quintic else 1):
                    if self.quintic and self.participants[src_n].can_give_derivatives(1):
                        # not silently a first-order hold in a run asked to be quintic
                        raise ValueError(f"interpolation 'quintic' of {s} -> {t}: {src_n} gives output "
                                         f"derivatives of order 1 only (the quintic needs order 2; use 'hermite')")
                    continue
                if self.options.ordering != "gauss-seidel" or rank[src_n] >= rank[tgt_n]:
                    raise ValueError(f"interpolation {interp!r} of {s} -> {t} needs the source stepped first "
                                     f"(Gauss-Seidel ordering with {src_n} before {tgt_n})")
                self.hermite.setdefault(tgt_n, []).append(s)
            for srcs in self.hermite.values():
                for s in srcs:
                    self._derivative_outputs.setdefault(_split(s)[0], []).append(_split(s)[1])
            for mean, companion in self.options.point_values.items():
                for s, t in conns:
                    if s == mean and _split(t)[0] in self._derivative_outputs:
                        self.companions.setdefault(_split(t)[0], []).append((_split(t)[1], companion))
            extra = tuple(dict.fromkeys(c for pairs in self.companions.values() for _, c in pairs))
            for c in extra:
                if _split(c)[0] not in self.participants:
                    raise ValueError(f"point_values: no participant {_split(c)[0]!r} for {c}")
            if self.quintic:   # each companion's rate: an unknown too, set as its inputs' first derivative
                for n, pairs in self.companions.items():
                    for inp, c in pairs:
                        if not self.participants[n].can_interpolate(inp):
                            raise ValueError(f"interpolation 'quintic': {n}.{inp} takes no input derivative, so "
                                             f"it cannot be handed the rate of {c}")
                for c in extra:
                    if not self.participants[_split(c)[0]].can_give_derivatives(1):
                        raise ValueError(f"interpolation 'quintic': {_split(c)[0]} gives no output derivatives, "
                                         f"so the rate of {c} is not known")
                    self._rates_of[_split(c)[0]].append(_split(c)[1])
                extra = extra + tuple(rate_name(c) for c in extra)
            self.sources = self.sources + tuple(c for c in extra if c not in self.sources)
            self.unknowns = self.unknowns + tuple(c for c in extra if c not in self.unknowns)
        self.nominal = np.array([float(self.options.nominal.get(s, 1.0)) for s in self.unknowns])
        rates = {rate_name(f"{n}.{v}") for n, names in self._rates_of.items() for v in names}
        self._outputs_of = {n: [_split(s)[1] for s in self.sources if _split(s)[0] == n and s not in rates]
                            for n in self.order}
        self._inputs_of = {n: [(s, _split(t)[1]) for s, t in conns if _split(t)[0] == n] for n in self.order}
        self.y_k: dict[str, float] | None = None
        self.y_prev: dict[str, float] | None = None
        self.yd_k: dict[str, float] = {}   # the Hermite sources' first derivatives at t_k [unit/s]
        self._yd_new: dict[str, float] = {}   # those at t_k + h of the last evaluation
        self.ydd_k: dict[str, float] = {}   # "quintic": their second derivatives at t_k [unit/s²]
        self._ydd_new: dict[str, float] = {}
        self.reports: list[StepReport] = []
        self.unconverged_steps: list[StepReport] = []
        self._V: list[list[np.ndarray]] = []  # IQN-ILS columns, one list per step (newest last)
        self._W: list[list[np.ndarray]] = []
        self._jacobian: np.ndarray | None = None
        self.n_evaluations = 0

    # -- helpers -------------------------------------------------------------
    def _read_outputs(self, n: str, into: dict) -> None:
        names = self._outputs_of[n]
        if names:
            into.update((f"{n}.{v}", float(val)) for v, val in zip(names, self.participants[n].get_outputs(names)))
        rates = self._rates_of[n]
        if rates:
            into.update((rate_name(f"{n}.{v}"), float(d))
                        for v, d in zip(rates, self.participants[n].get_output_derivatives(rates)))

    def _read_sources(self) -> dict[str, float]:
        out: dict[str, float] = {}
        for n in self.order:
            self._read_outputs(n, out)
        return out

    def initialize(self):
        """Read the sources at t0 (the participants are initialized), and the Hermite sources' derivatives."""
        self.y_k = self._read_sources()
        self.y_prev = None
        self.yd_k, self.ydd_k = {}, {}
        for n in self.order:
            companion_inputs = {inp for inp, _ in self.companions.get(n, ())}
            restore = {inp: self.y_k[src] for src, inp in self._inputs_of[n] if inp in companion_inputs}
            self._read_derivatives(n, self.y_k, self.yd_k, self.ydd_k, restore)

    def _read_derivatives(self, n: str, values: Mapping[str, float], into: dict, into2: dict,
                          restore: Mapping[str, float]) -> None:
        """The first derivatives of n's Hermite sources at its current time into `into` (and with "quintic"
        the second into `into2`); n's inputs fed by a step mean set first to their companion's value in
        `values` (with "quintic" their first derivative to the companion's rate there), then back to
        `restore` (input → value; derivative 0, the step mean's)."""
        names = self._derivative_outputs.get(n)
        if not names:
            return
        p = self.participants[n]
        pairs = self.companions.get(n, [])
        if pairs:
            p.set_inputs({inp: values[c] for inp, c in pairs},
                         {inp: values[rate_name(c)] for inp, c in pairs} if self.quintic else {})
        into.update((f"{n}.{v}", float(d)) for v, d in zip(names, p.get_output_derivatives(names)))
        if self.quintic:
            into2.update((f"{n}.{v}", float(d)) for v, d in zip(names, p.get_output_derivatives(names, 2)))
        if pairs:
            p.set_inputs(dict(restore), {inp: 0.0 for inp, _ in pairs} if self.quintic else {})

    def _evaluate(self, x: np.ndarray, t: float, h: float, states, restore: bool) -> np.ndarray:
        """G(x): every participant from t_k (restored unless first), its inputs from x, or (Gauss–Seidel)
        from the fresh output of a source that has already stepped in this evaluation."""
        guess = dict(zip(self.unknowns, x))
        fresh: dict[str, float] = {}
        serial = self.options.ordering == "gauss-seidel"
        self._yd_new = yd1 = {}   # the Hermite sources' derivatives at t + h of this evaluation
        self._ydd_new = ydd1 = {}
        for n in self.order:
            p = self.participants[n]
            if restore:
                p.set_state(states[n])
            values, derivs = {}, {}
            cubic = self.hermite.get(n, ())
            for src, inp in self._inputs_of[n]:
                y0 = self.y_k[src]
                y1 = fresh[src] if (serial and src in fresh) or src not in guess else guess[src]
                if _split(src)[1] in self.options.step_means:   # the mean over this step: held, its integral exact
                    values[inp] = y1
                    if p.can_interpolate(inp):
                        derivs[inp] = 0.0
                elif src in cubic and self.quintic:   # the quintic Hermite's Taylor coefficients (orders 1 to 5)
                    values[inp], derivs[inp] = y0, quintic_derivatives(h, (y0, self.yd_k[src], self.ydd_k[src]),
                                                                       (y1, yd1[src], ydd1[src]))
                elif src in cubic:   # the cubic Hermite's Taylor coefficients at t (orders 1 to 3)
                    values[inp], derivs[inp] = y0, hermite_derivatives(h, y0, y1, self.yd_k[src], yd1[src])
                elif p.can_interpolate(inp):
                    values[inp], derivs[inp] = y0, (y1 - y0) / h
                else:
                    values[inp] = 0.5 * (y0 + y1) if self.options.hold == "mean" else y1
            p.set_inputs(values, derivs)
            p.do_step(t, h)
            self._read_outputs(n, fresh)
            if n in self._derivative_outputs:
                self._read_derivatives(n, guess, yd1, ydd1,
                                       {inp: values[inp] for inp, _ in self.companions.get(n, ())})
        self.n_evaluations += 1
        return np.array([fresh[q] for q in self.unknowns])

    def _scaled(self, r: np.ndarray, g: np.ndarray) -> float:
        s = np.maximum(np.abs(g), self.nominal)
        return float(np.max(np.abs(r) / s))

    # -- the step ----------------------------------------------------------------
    def step(self, t: float, h: float) -> StepReport:
        """Take the macro step [t, t + h] iteratively; raise CouplingError if it is refused."""
        if self.y_k is None:
            raise RuntimeError("call initialize() first")
        o = self.options
        t_start = _time.perf_counter()
        states = {n: self.participants[n].get_state() for n in self.order}
        xk = np.array([self.y_k[q] for q in self.unknowns])
        if o.predictor == "linear" and self.y_prev is not None:
            x = 2.0 * xk - np.array([self.y_prev[q] for q in self.unknowns])
        else:
            x = xk.copy()
        residuals, V_new, W_new = [], [], []  # scaled residuals; this step's IQN-ILS columns
        r_old = g_old = g = r = failure = None
        omega, converged, i = o.relaxation, False, 0
        try:
            while i < o.max_iterations:
                g = self._evaluate(x, t, h, states, restore=i > 0)
                i += 1
                r = g - x
                e = self._scaled(r, g)
                residuals.append(e)
                if not math.isfinite(e):
                    failure = "the residual is not finite"
                    break
                if e <= o.tolerance:
                    converged = True
                    break
                if i >= o.max_iterations:
                    break
                # -- update ---------------------------------------------------
                if o.method == "fixed-point":
                    x_next = x + o.relaxation * r
                elif o.method == "aitken":
                    if r_old is not None:
                        dr = r - r_old
                        denom = float(dr @ dr)
                        omega = -omega * float(r_old @ dr) / denom if denom > 0 else omega
                    x_next = x + omega * r
                elif o.method == "iqn-ils":
                    if r_old is not None:
                        V_new.append(r - r_old)
                        W_new.append(g - g_old)
                    cols_v = [c for cols in self._V for c in cols] + V_new
                    cols_w = [c for cols in self._W for c in cols] + W_new
                    cols_v, cols_w = cols_v[-o.max_columns:], cols_w[-o.max_columns:]
                    if cols_v:
                        V = np.column_stack(cols_v)
                        W = np.column_stack(cols_w)
                        c = np.linalg.lstsq(V, -r, rcond=1e-12)[0]
                        x_next = g + W @ c
                    else:
                        x_next = x + o.relaxation * r
                else:  # newton
                    if self._jacobian is None or (r_old is not None and
                                                  np.linalg.norm(r) > o.jacobian_rate * np.linalg.norm(r_old)):
                        self._jacobian = self._fd_jacobian(x, g, t, h, states)
                        i += x.size
                    x_next = x - np.linalg.solve(self._jacobian - np.eye(x.size), r)
                r_old, g_old, x = r, g, x_next
        except CouplingError:
            raise
        except Exception as exc:  # a participant refused a step: the macro step is refused
            self._release(states, restore=True)
            raise CouplingError(f"macro step from t = {t!r} s by {h!r} s refused: a participant failed in "
                                f"evaluation {i + 1} ({type(exc).__name__}: {exc})", t, h, o.method, i,
                                residuals) from exc
        seconds = _time.perf_counter() - t_start
        report = StepReport(t, i, residuals, converged, seconds)
        if not converged:
            why = failure or f"not converged in {i} evaluations (max_iterations = {o.max_iterations})"
            text = (f"macro step from t = {t!r} s by {h!r} s, method {o.method}: {why}; scaled residual "
                    f"{residuals[-1] if residuals else math.nan:.3e} > tolerance {o.tolerance:g} "
                    f"(history {', '.join(f'{e:.2e}' for e in residuals)})")
            if o.on_failure == "refuse" or failure is not None:
                self._release(states, restore=True)
                raise CouplingError(text + "; the step was refused: every participant is back at t = "
                                    f"{t!r} s", t, h, o.method, i, residuals)
            warnings.warn(text + "; accepted (on_failure='accept')", CouplingWarning, stacklevel=2)
            self.unconverged_steps.append(report)
        self._release(states)
        if o.method == "iqn-ils" and o.reuse > 0:
            if V_new:
                self._V.append(V_new)
                self._W.append(W_new)
            del self._V[:-o.reuse], self._W[:-o.reuse]
        self.y_prev = self.y_k
        self.y_k = self._read_sources()
        self.yd_k = dict(self._yd_new)   # those of the accepted (last) evaluation
        self.ydd_k = dict(self._ydd_new)
        self.reports.append(report)
        return report

    def _fd_jacobian(self, x, g, t, h, states) -> np.ndarray:
        n = x.size
        J = np.empty((n, n))
        for j in range(n):
            d = self.options.fd_step * max(abs(x[j]), self.nominal[j])
            xp = x.copy()
            xp[j] += d
            J[:, j] = (self._evaluate(xp, t, h, states, restore=True) - g) / d
        return J

    def _release(self, states, restore: bool = False):
        """Free the saved states, after restoring every participant to them if asked (best effort)."""
        for n in self.order:
            for action in (("set_state", "free_state") if restore else ("free_state",)):
                try:
                    getattr(self.participants[n], action)(states[n])
                except Exception:
                    pass

    def summary(self) -> dict:
        """Evaluations per accepted step (mean, max, and per step), steps, unconverged steps, total wall time [s]."""
        its = np.array([r.iterations for r in self.reports]) if self.reports else np.zeros(1)
        return {"steps": len(self.reports), "iterations_mean": float(its.mean()), "iterations_max": int(its.max()),
                "iterations": [r.iterations for r in self.reports],
                "evaluations": self.n_evaluations, "unconverged_steps": len(self.unconverged_steps),
                "seconds": float(sum(r.seconds for r in self.reports))}


def hermite_derivatives(h: float, y0: float, y1: float, d0: float, d1: float) -> tuple[float, float, float]:
    """(y′, y″, y‴) at the start of [t, t + h] [s] of the cubic Hermite through y0, d0 = y′(t) and y1,
    d1 = y′(t + h): its Taylor polynomial at t, y(t + s) = y0 + y′ s + y″ s² / 2 + y‴ s³ / 6, which is
    what fmi2SetRealInputDerivatives of orders 1 to 3 hands over (linkdamp.kinematics.
    PolynomialCrankMotion.hermite: the same cubic)."""
    slope = (y1 - y0) / h
    c2 = (3.0 * slope - 2.0 * d0 - d1) / h
    c3 = (d0 + d1 - 2.0 * slope) / (h * h)
    return d0, 2.0 * c2, 6.0 * c3


def quintic_derivatives(h: float, start, end) -> tuple[float, float, float, float, float]:
    """(y′, …, y⁽⁵⁾) at the start of [t, t + h] [s] of the quintic Hermite through start = (y, y′, y″) at
    t and end = (y, y′, y″) at t + h: its Taylor polynomial at t, what fmi2SetRealInputDerivatives of
    orders 1 to 5 hands over (linkdamp.kinematics.quintic_hermite_derivatives, which
    PolynomialCrankMotion.quintic's speed is)."""
    return quintic_hermite_derivatives(h, start, end)


def rate_name(source: str) -> str:
    """The coupling unknown of the first time derivative of output `source` ("linkage.crank_torque" →
    "linkage.der(crank_torque)")."""
    component, variable = _split(source)
    return f"{component}.der({variable})"


# --------------------------------------------------------------------------- FMUs

class FmuParticipant:
    """A participant on a :class:`harness.fmi.Instance` (canGetAndSetFMUstate required). Inputs that
    take a derivative (fmi2SetRealInputDerivatives): ``interpolate`` None, the Real continuous inputs
    if the FMU declares canInterpolateInputs; True / False: all / none; or exactly those named."""

    def __init__(self, instance, interpolate=None):
        self.instance = instance
        self.name = instance.name
        md = instance.archive.model_description
        cs = md.coSimulation
        if not cs.canGetAndSetFMUstate:
            raise ValueError(f"{instance.archive.path.name} cannot get and set its FMU state "
                             "(canGetAndSetFMUstate): an iterated step needs rollback")
        continuous = {v.name for v in md.modelVariables if v.causality == "input" and v.type == "Real"
                      and (v.variability or "continuous") == "continuous"}
        if interpolate is None:
            self._interpolates = continuous if cs.canInterpolateInputs else set()
        elif isinstance(interpolate, bool):
            self._interpolates = continuous if interpolate else set()
        else:
            names = set(interpolate)
            bad = sorted(names - continuous)
            if bad:
                raise ValueError(f"{instance.archive.path.name}: interpolate names {bad}, which are not Real "
                                 f"continuous inputs (those are {sorted(continuous)})")
            if names and not cs.canInterpolateInputs:
                raise ValueError(f"{instance.archive.path.name} does not declare canInterpolateInputs: "
                                 f"it takes no input derivatives (asked for {sorted(names)})")
            self._interpolates = names
        self._writers, self._readers, self._derivatives = {}, {}, {}
        self._max_output_order = int(cs.maxOutputDerivativeOrder or 0)
        self.time = None

    def can_interpolate(self, input_name: str) -> bool:
        return input_name in self._interpolates

    def can_give_derivatives(self, order: int = 1) -> bool:
        """True if the FMU gives its outputs' derivatives of `order` (maxOutputDerivativeOrder >= order)."""
        return self._max_output_order >= order

    def get_output_derivatives(self, names, order: int = 1):
        """The time derivatives of `order` of outputs `names` at the FMU's time (fmi2GetRealOutputDerivatives)."""
        vr, orders, buf = self._derivative_arrays(self._readers, [(n, order) for n in names])
        self.instance.call("fmi2GetRealOutputDerivatives", vr, len(names), orders, buf, time=self.time,
                           detail=f"reading the derivatives of order {order} of " + ", ".join(names))
        return list(buf)

    def _derivative_arrays(self, cache, entries):
        """(valueReferences, orders, values) as ctypes arrays for entries [(variable name, order), ...], made
        once per entries and kept in `cache` (keyed by ("der",) + entries)."""
        key = ("der",) + tuple(entries)
        arrays = cache.get(key)
        if arrays is None:
            from fmpy.fmi2 import fmi2Integer, fmi2Real, fmi2ValueReference

            m = len(entries)
            arrays = cache[key] = ((fmi2ValueReference * m)(*[self.instance.variable(n).valueReference
                                                              for n, _ in entries]),
                                   (fmi2Integer * m)(*[o for _, o in entries]), (fmi2Real * m)())
        return arrays

    def get_state(self):
        return self.instance.get_state()

    def set_state(self, state):
        self.instance.set_state(state)

    def free_state(self, state):
        self.instance.free_state(state)

    def do_step(self, t, h):
        self.instance.step(t, h)

    def set_inputs(self, values, derivatives):
        if values:
            key = tuple(values)
            if key not in self._writers:
                self._writers[key] = self.instance.real_writer(list(key))
            self._writers[key](list(values.values()), self.time)
        if derivatives:
            # orders 1 .. len(value) of an input whose value is a tuple of derivatives, order 1 of the others
            series = [(n, v if isinstance(v, tuple) else (v,)) for n, v in derivatives.items()]
            entries = [(n, k + 1) for n, ds in series for k in range(len(ds))]
            vr, order, buf = self._derivative_arrays(self._derivatives, entries)
            buf[:] = [float(d) for _, ds in series for d in ds]
            self.instance.call("fmi2SetRealInputDerivatives", vr, len(entries), order, buf, time=self.time,
                               detail="setting the derivatives of " + ", ".join(derivatives))

    def get_outputs(self, names):
        key = tuple(names)
        if key not in self._readers:
            self._readers[key] = self.instance.real_reader(list(key))
        return self._readers[key](self.time)


class CouplingMaster(CosimMaster):
    """:class:`harness.master.CosimMaster` whose ``algorithm`` may also be one of METHODS: every macro
    step iterated with rollback (:class:`CoupledStep`, options ``coupling``, its method replaced);
    interpolate: component → FmuParticipant's ``interpolate``. A refused step raises CouplingError
    and leaves every instance at its start."""

    def __init__(self, components, connections, step_size, *, algorithm: str = "iqn-ils",
                 coupling: CouplingOptions | None = None, interpolate: Mapping[str, object] | None = None, **kwargs):
        iterative = algorithm in METHODS
        super().__init__(components, connections, step_size, algorithm="gauss-seidel" if iterative else algorithm,
                         **kwargs)
        self.algorithm = algorithm
        self.options = replace(coupling or CouplingOptions(), method=algorithm) if iterative else None
        self._interpolate = dict(interpolate or {})
        self.coupling: CoupledStep | None = None

    def initialize(self):
        super().initialize()
        if self.options is not None:
            parts = {n: FmuParticipant(self.instances[n], self._interpolate.get(n)) for n in self.order}
            self.coupling = CoupledStep(parts, self.connections, self.options, self.order)
            self.coupling.initialize()

    def do_step(self):
        if self.coupling is None:
            return super().do_step()
        t = self.time
        for p in self.coupling.participants.values():
            p.time = t
        self.coupling.step(t, self.time_at(self._k + 1) - t)
        self._k += 1

    def coupling_summary(self) -> dict:
        """CoupledStep.summary() of the iterated steps so far ({} for an explicit run)."""
        return self.coupling.summary() if self.coupling is not None else {}
