"""Switching structure of a multiple-shooting solution, and its Pontryagin check.

For a result of :mod:`ocp.shooting` (any dynamics, one control component at a
time) this module finds

* arcs: runs of intervals with the control at its lower bound, at its upper
  bound, or in between ("interior": a singular-arc candidate, or, when a state
  bound is active along it, a boundary arc of that state constraint);
* switch times: the junctions between arcs;
* the switching function ``sigma(t) = lambda(t)^T df/du`` (the coefficient of u
  in the Hamiltonian ``H = lambda^T f`` for a control-affine f), from the
  recovered costates, and whether its sign agrees with the control: by the
  minimum principle ``u = u_min`` where ``sigma > 0``, ``u = u_max`` where
  ``sigma < 0`` and ``sigma = 0`` on a singular arc;
* the Hamiltonian along the solution, which must be constant and equal to
  ``-(d phi/d t_f)`` (zero for a free final time the objective does not contain).

Grid effects.  A piecewise-constant control cannot switch inside an interval; the
NLP puts an intermediate value on the interval that contains the switch.  A run
of at most ``max_transition_intervals`` such intervals between two arcs (not on a
state bound) is therefore read as a bang-bang transition with the same impulse
``integral u dt``: between a lower and an upper arc it is one switch at the time
that conserves the impulse; between two arcs at the same bound it is a short arc
at the opposite bound whose duration conserves the impulse.  The switch times
then converge with the mesh instead of snapping to grid points.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ocp.shooting import ShootingResult


@dataclass(frozen=True)
class Arc:
    """One arc of the control, times in s.

    ``state_bounds`` lists the indices of states held at a bound along an interior
    arc (a boundary arc of a state constraint); it is empty for a singular
    candidate and for bang arcs.
    """

    kind: str
    start_s: float
    end_s: float
    state_bounds: tuple = ()

    def label(self, state_names=None) -> str:
        if not self.state_bounds:
            return self.kind
        names = [state_names[i] if state_names else f"x{i}" for i in self.state_bounds]
        return f"{self.kind}({','.join(names)} bound)"

    def to_dict(self, state_names=None) -> dict:
        return {"kind": self.kind, "start_s": self.start_s, "end_s": self.end_s,
                "state_bounds": [state_names[i] if state_names else i for i in self.state_bounds]}


@dataclass(frozen=True)
class Chattering:
    """Bang arcs alternating with geometrically shrinking lengths (Fuller's phenomenon).

    ``ratio`` is the length ratio of the two longest (best resolved) consecutive
    arcs of the run, ``accumulation`` the time where the geometric series of the
    resolved arcs' lengths sums to, in the problem's time unit.
    """

    start: float
    resolved_arcs: int
    ratio: float
    accumulation: float


@dataclass(frozen=True)
class Structure:
    """Structure of one control component of a :class:`~ocp.shooting.ShootingResult`.

    ``interval_kind`` and ``sign_check`` have one entry per interval; ``sign_check``
    is ``"agrees"``, ``"disagrees"``, ``"switch"`` (an intermediate control where
    sigma changes sign inside the interval) or ``"exempt"`` (a state bound is
    active: the switching function of the plain Hamiltonian need not vanish there).
    ``switching_function`` (N+1,) is at the nodes with the control of the interval
    starting there; ``sigma_scale`` is its largest magnitude.  ``hamiltonian``
    (N+1,) likewise; ``hamiltonian_scale`` is the largest ``sum_i |lambda_i f_i|``,
    the size H would have without cancellation.
    """

    arcs: tuple
    interval_kind: tuple
    switching_function: np.ndarray
    sigma_scale: float
    sign_check: tuple
    hamiltonian: np.ndarray
    hamiltonian_scale: float
    t: np.ndarray
    time_unit: str = ""
    chattering: Chattering | None = None

    @property
    def switch_times(self) -> np.ndarray:
        """Junction times between consecutive arcs, s."""
        return np.array([a.end_s for a in self.arcs[:-1]])

    @property
    def switch_count(self) -> int:
        return max(len(self.arcs) - 1, 0)

    @property
    def sequence(self) -> tuple:
        """Arc kinds in time order, e.g. ('lower', 'upper')."""
        return tuple(a.kind for a in self.arcs)

    @property
    def sign_agrees(self) -> bool:
        """True when no interval disagrees with the minimum principle."""
        return "disagrees" not in self.sign_check

    @property
    def is_bang_bang_one_switch(self) -> bool:
        return len(self.arcs) == 2 and {a.kind for a in self.arcs} == {"lower", "upper"}

    @property
    def hamiltonian_spread(self) -> float:
        """(max H - min H) / hamiltonian_scale: 0 for an exactly constant H."""
        return float(np.ptp(self.hamiltonian) / self.hamiltonian_scale) if self.hamiltonian_scale > 0 else 0.0

    def describe(self, state_names=None) -> str:
        """One line, e.g. 'lower 0-1881 s | upper 1881-2266 s' (no unit for a dimensionless time)."""
        unit = f" {self.time_unit}" if self.time_unit else ""
        text = " | ".join(f"{a.label(state_names)} {a.start_s:.6g}-{a.end_s:.6g}{unit}" for a in self.arcs)
        if self.chattering is not None:
            c = self.chattering
            text += (f" (chattering from {c.start:.6g}{unit}: {c.resolved_arcs} arcs, ratio {c.ratio:.4g}, "
                     f"accumulating at {c.accumulation:.6g}{unit})")
        return text


@lru_cache(maxsize=None)
def _hamiltonian_parts(f: ca.Function) -> ca.Function:
    """(x, u, p, lambda) -> (H, df/du^T lambda, sum |lambda_i f_i|), built once per f."""
    x, u, p = (ca.SX.sym(n, f.size1_in(i)) for i, n in enumerate("xup"))
    lam = ca.SX.sym("lam", f.size1_in(0))
    xdot = f(x, u, p)
    ham = ca.dot(lam, xdot)
    return ca.Function(f"hamiltonian_{f.name()}", [x, u, p, lam],
                       [ham, ca.jacobian(xdot, u).T @ lam, ca.sum1(ca.fabs(lam * xdot))])


def _merge(kinds, bound_sets):
    """Runs of equal (kind, active state bounds): list of [kind, first, last, bounds]."""
    runs = []
    for k, (kind, bounds) in enumerate(zip(kinds, bound_sets)):
        if runs and runs[-1][0] == kind and runs[-1][3] == bounds:
            runs[-1][2] = k
        else:
            runs.append([kind, k, k, bounds])
    return runs


def analyse(result: ShootingResult, control: int = 0, *, control_tol: float = 5e-3,
            state_tol: float = 1e-2, sigma_tol: float = 1e-2,
            max_transition_intervals: int = 3) -> Structure:
    """Arcs, switches, switching function and Hamiltonian of one control component.

    Parameters
    ----------
    result : ShootingResult
        Any multiple-shooting solution (bounds are read from ``result.data``).
    control : int
        Index of the control component.
    control_tol : float
        An interval is at a bound when within ``control_tol * (u_max - u_min)`` of it.
    state_tol : float
        A state bound is active at a node when within ``state_tol`` times that
        state's excursion (max - min) on the solution: relative to each state's own
        scale, so a mass sitting 8e-4 above its bound out of a 0.4 excursion counts.
    sigma_tol : float
        Sign agreement tolerance, relative to the largest ``|sigma|``.
    max_transition_intervals : int
        Longest run of intermediate controls read as a grid-smeared switch.
    """
    d = result.data
    nu = result.u.shape[1]
    if not 0 <= control < nu:
        raise ValueError(f"control must be in [0, {nu - 1}], got {control}")
    if not 0 < control_tol < 0.5:
        raise ValueError(f"control_tol must be in (0, 0.5), got {control_tol}")
    if not 0 < sigma_tol < 1:
        raise ValueError(f"sigma_tol must be in (0, 1), got {sigma_tol}")
    if max_transition_intervals < 0:
        raise ValueError(f"max_transition_intervals must be >= 0, got {max_transition_intervals}")
    lo, hi = d.control_lower[control], d.control_upper[control]
    if not (np.isfinite(lo) and np.isfinite(hi) and hi > lo):
        raise ValueError(f"control {control} needs finite bounds with upper > lower, got [{lo}, {hi}]")
    t, x, u = result.t, result.x, result.u
    n = len(u)
    uc = u[:, control]
    band = control_tol * (hi - lo)
    kinds = np.where(uc <= lo + band, "lower", np.where(uc >= hi - band, "upper", "interior"))

    # active state bounds at both ends of an interval, within state_tol of each state's excursion
    tol = state_tol * np.maximum(np.ptp(x, axis=0), 1e-9 * d.state_scale)
    lower_b, upper_b = np.array(d.state_lower), np.array(d.state_upper)
    at_bound = (np.abs(x - lower_b) <= tol) | (np.abs(x - upper_b) <= tol)
    both = at_bound[:-1] & at_bound[1:]
    bound_sets = [tuple(np.flatnonzero(both[k])) if kinds[k] == "interior" else () for k in range(n)]

    # switching function and Hamiltonian at the nodes
    parts = _hamiltonian_parts(result.problem.dynamics).map(n + 1)
    u_nodes = np.vstack([u, u[-1:]])
    ham, hu, size = (np.asarray(v) for v in parts(x.T, u_nodes.T, np.tile(d.params, (n + 1, 1)).T,
                                                   result.costates.T))
    sigma = hu[control]
    sigma_scale = float(np.max(np.abs(sigma))) or 1.0
    s = sigma / sigma_scale

    checks = []
    for k in range(n):
        a, b = s[k], s[k + 1]
        if bound_sets[k]:
            checks.append("exempt")
        elif kinds[k] == "lower":
            checks.append("agrees" if 0.5 * (a + b) >= -sigma_tol else "disagrees")
        elif kinds[k] == "upper":
            checks.append("agrees" if 0.5 * (a + b) <= sigma_tol else "disagrees")
        elif abs(0.5 * (a + b)) <= sigma_tol:
            checks.append("agrees")
        else:
            checks.append("switch" if a * b <= 0 or min(abs(a), abs(b)) <= sigma_tol else "disagrees")

    arcs = _arcs(t, uc, kinds, bound_sets, lo, hi, max_transition_intervals)
    return Structure(arcs=tuple(arcs), interval_kind=tuple(kinds), switching_function=sigma,
                     sigma_scale=sigma_scale, sign_check=tuple(checks), hamiltonian=ham.ravel(),
                     hamiltonian_scale=float(np.max(size)), t=t.copy(), time_unit=d.time_unit,
                     chattering=_chattering(arcs, t[-1] - t[0]))


def _chattering(arcs, duration, min_arcs: int = 3, max_ratio: float = 0.8) -> Chattering | None:
    """The first run of >= min_arcs alternating bang arcs, each shorter than max_ratio times the
    one before, that ends the solution or runs into an interior arc (the smeared accumulation).

    The first arc of the solution is left out (it starts from the given initial state, not
    from a switch), and so is the last arc of the run (the grid truncates it)."""
    bang = [a.kind in ("lower", "upper") for a in arcs]
    lengths = np.array([a.end_s - a.start_s for a in arcs])
    for i in range(1, len(arcs)):
        j = i
        while j + 1 < len(arcs) and bang[j + 1] and bang[j] and lengths[j + 1] < max_ratio * lengths[j]:
            j += 1
        if j - i + 1 >= min_arcs and (j + 1 == len(arcs) or not bang[j + 1]):
            resolved = lengths[i:j]  # the run without its grid-truncated last arc
            ratio = float(resolved[1] / resolved[0])
            accumulation = arcs[i].start_s + float(np.sum(resolved)) + resolved[-1] * ratio / (1 - ratio)
            return Chattering(float(arcs[i].start_s), j - i + 1, ratio, accumulation)
    return None


def _arcs(t, uc, kinds, bound_sets, lo, hi, max_transition):
    """Arcs with grid-smeared switches read back as impulse-conserving switches."""
    runs = _merge(list(kinds), bound_sets)
    value = {"lower": lo, "upper": hi}
    transition = [r[0] == "interior" and not r[3] and r[2] - r[1] + 1 <= max_transition
                  and len(runs) > 1 for r in runs]
    segments = []  # (kind, start, end, bounds)
    for i, (kind, first, last, bounds) in enumerate(runs):
        t0, t1 = t[first], t[last + 1]
        if not transition[i]:
            segments.append((kind, t0, t1, bounds))
            continue
        # neighbours of a transition are never transitions (equal runs are merged)
        left = runs[i - 1] if i > 0 else None
        right = runs[i + 1] if i + 1 < len(runs) else None
        left, right = left or right, right or left
        v_left = value.get(left[0], uc[left[2]])
        v_right = value.get(right[0], uc[right[1]])
        h = np.diff(t[first:last + 2])
        excess = float(np.sum((uc[first:last + 1] - v_right) * h))
        if not np.isclose(v_left, v_right):
            # one switch, at the time that conserves the impulse
            s = float(np.clip(t0 + excess / (v_left - v_right), t0, t1))
            segments += [(left[0], t0, s, left[3]), (right[0], s, t1, right[3])]
            continue
        # the same value on both sides: a short arc at the farther bound
        opposite = "upper" if abs(hi - v_left) > abs(lo - v_left) else "lower"
        pulse = float(np.clip(excess / (value[opposite] - v_left), 0, t1 - t0))
        dev = np.abs(uc[first:last + 1] - v_left) * h
        centre = np.sum(dev * 0.5 * (t[first:last + 1] + t[first + 1:last + 2])) / max(np.sum(dev), 1e-300)
        if i == 0:
            c0 = t0
        elif i == len(runs) - 1:
            c0 = t1 - pulse
        else:
            c0 = float(np.clip(centre - pulse / 2, t0, t1 - pulse))
        segments += [(left[0], t0, c0, left[3]), (opposite, c0, c0 + pulse, ()),
                     (left[0], c0 + pulse, t1, left[3])]
    arcs = []
    for kind, start, end, bounds in segments:
        if end - start <= 1e-9 * (t[-1] - t[0]):  # no zero-length arcs
            continue
        if arcs and arcs[-1].kind == kind and arcs[-1].state_bounds == tuple(bounds):
            arcs[-1] = Arc(kind, arcs[-1].start_s, float(end), arcs[-1].state_bounds)
        else:
            arcs.append(Arc(kind, float(start), float(end), tuple(int(b) for b in bounds)))
    return arcs
