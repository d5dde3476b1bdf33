"""An optimal control problem in Mayer form: its functions, one case's numbers, a guess.

The problem (what) is kept apart from the method (how, :mod:`ocp.shooting`):

* :class:`OptimalControlProblem` holds the *functions*: dynamics, Mayer objective
  ``phi(x_f, t_f, q)``, optional terminal constraints ``psi(x_f, t_f, q)`` and path
  constraints ``c(x, u, p)``.  It is the structure the NLP is built from.
* :class:`ProblemData` holds the *numbers* of one case: dynamics parameters ``p``,
  problem constants ``q``, initial state, bounds, and the scales.  They enter the
  NLP as parameters, so one built solver serves a whole sweep.
* :class:`Guess` is an initial guess on any time grid.
"""

from __future__ import annotations

from dataclasses import dataclass

import casadi as ca
import numpy as np


@dataclass(frozen=True)
class OptimalControlProblem:
    """Functions of an optimal control problem in Mayer form (the NLP's structure).

    Parameters
    ----------
    dynamics : casadi.Function
        ``f(x, u, p) -> xdot``, SI.
    objective : casadi.Function
        ``phi(x_f, t_f, q) -> scalar`` to be minimised (a Lagrange term is written
        as one more state).
    terminal : casadi.Function, optional
        ``psi(x_f, t_f, q) -> vector``; bounds in :class:`ProblemData`.  Simple
        terminal values are cheaper as ``ProblemData.final_lower/upper``.
    path : casadi.Function, optional
        ``c(x, u, p) -> vector`` imposed at every node (with the control of the
        interval that starts there, the last node with the last control).
    n_static : int
        Static parameters: decision variables, constant in time, that take the place
        of the last ``n_static`` entries of both ``p`` (dynamics, path) and ``q``
        (objective, terminal), e.g. the bound of a min-max problem.
    """

    dynamics: ca.Function
    objective: ca.Function
    terminal: ca.Function | None = None
    path: ca.Function | None = None
    n_static: int = 0

    def __post_init__(self) -> None:
        f = self.dynamics
        if f.n_in() != 3 or f.n_out() != 1:
            raise ValueError(f"dynamics must be f(x, u, p) -> xdot, got {f.n_in()} inputs, {f.n_out()} "
                             "outputs")
        if f.size1_out(0) != f.size1_in(0):
            raise ValueError("dynamics: xdot must have as many entries as x")
        for name in ("objective", "terminal"):
            g = getattr(self, name)
            if g is None:
                continue
            if g.n_in() != 3 or g.size1_in(0) != self.nx or g.size1_in(1) != 1:
                raise ValueError(f"{name} must be a function of (x_f[{self.nx}], t_f, q)")
            if g.size1_in(2) != self.nq:
                raise ValueError(f"{name}: q has {g.size1_in(2)} entries, objective has {self.nq}")
        if not (isinstance(self.n_static, int) and 0 <= self.n_static <= min(self.np_, self.nq)):
            raise ValueError(f"n_static must be an integer in [0, min(len p, len q) = "
                             f"{min(self.np_, self.nq)}], got {self.n_static}")
        if self.objective.size1_out(0) != 1:
            raise ValueError("objective must return a scalar")
        path = self.path
        if path is not None and (path.n_in() != 3 or path.size1_in(0) != self.nx
                                 or path.size1_in(1) != self.nu or path.size1_in(2) != self.np_):
            raise ValueError("path must be a function of (x, u, p) with the dynamics' sizes")

    @property
    def nx(self) -> int:
        return self.dynamics.size1_in(0)

    @property
    def nu(self) -> int:
        return self.dynamics.size1_in(1)

    @property
    def np_(self) -> int:
        return self.dynamics.size1_in(2)

    @property
    def nq(self) -> int:
        return self.objective.size1_in(2)

    @property
    def n_terminal(self) -> int:
        return 0 if self.terminal is None else self.terminal.size1_out(0)

    @property
    def n_path(self) -> int:
        return 0 if self.path is None else self.path.size1_out(0)

    @property
    def n_parameters(self) -> int:
        """Length of the NLP parameter vector (:meth:`ProblemData.nlp_parameters`)."""
        return self.np_ + self.nq + self.nx + self.nu + 2 + self.n_terminal + self.n_path + self.n_static


def split_parameters(par, s_scaled, pr: OptimalControlProblem) -> tuple:
    """(p, q, x_scale, u_scale, t_scale, objective_scale, terminal_scale, path_scale) from the NLP
    parameters (symbolic), the static parameters (scaled) in place of the tails of p and q."""
    n_p, nq, ns = pr.np_, pr.nq, pr.n_static
    offs = np.cumsum([0, n_p, nq, pr.nx, pr.nu, 1, 1, pr.n_terminal, pr.n_path, ns])
    p, q, xs, us = (par[offs[i]:offs[i + 1]] for i in range(4))
    if ns:
        s_phys = s_scaled * par[offs[8]:offs[9]]
        p = ca.vertcat(p[:n_p - ns], s_phys) if n_p > ns else s_phys
        q = ca.vertcat(q[:nq - ns], s_phys) if nq > ns else s_phys
    return p, q, xs, us, par[offs[4]], par[offs[5]], par[offs[6]:offs[7]], par[offs[7]:offs[8]]


def _vec(value, n, name, default=None):
    """value as a float array of length n (a scalar, not a 1-list, is broadcast)."""
    if value is None:
        value = default
    scalar = np.ndim(value) == 0
    arr = np.array(value, dtype=float).ravel()
    if scalar and n != 1:
        arr = np.full(n, arr[0])
    if arr.size != n:
        raise ValueError(f"{name} must have {n} entries, got {arr.size}")
    if np.any(np.isnan(arr)):
        raise ValueError(f"{name} must not contain NaN")
    return arr


@dataclass(frozen=True)
class ProblemData:
    """Numbers of one case (SI); all arrays, checked on construction.

    ``initial_state`` fixes x(0), unless ``initial_lower/upper`` free some components
    (then it is their guess).  ``static_lower/upper/scale`` bound and scale the
    problem's static parameters, whose guess is the tail of ``params``.
    ``state_lower/upper`` hold at nodes 1..N, ``final_lower/upper`` additionally at
    node N.  ``tf_lower == tf_upper`` fixes the final time.  Scales must be positive
    and make the scaled quantities near 1.
    ``terminal_*`` and ``path_*`` bound and scale the problem's ``psi`` and ``c``.
    ``time_unit`` names the unit of time for reports ("s"; empty for a dimensionless problem).
    """

    problem: OptimalControlProblem
    params: np.ndarray
    initial_state: np.ndarray
    control_lower: np.ndarray
    control_upper: np.ndarray
    tf_lower: float
    tf_upper: float
    q: np.ndarray = None
    state_lower: np.ndarray = None
    state_upper: np.ndarray = None
    final_lower: np.ndarray = None
    final_upper: np.ndarray = None
    terminal_lower: np.ndarray = None
    terminal_upper: np.ndarray = None
    path_lower: np.ndarray = None
    path_upper: np.ndarray = None
    state_scale: np.ndarray = None
    control_scale: np.ndarray = None
    time_scale: float = 1.0
    objective_scale: float = 1.0
    terminal_scale: np.ndarray = None
    path_scale: np.ndarray = None
    time_unit: str = ""
    initial_lower: np.ndarray = None
    initial_upper: np.ndarray = None
    static_lower: np.ndarray = None
    static_upper: np.ndarray = None
    static_scale: np.ndarray = None

    def __post_init__(self) -> None:
        pr = self.problem
        nx, nu = pr.nx, pr.nu
        set_ = lambda k, v: object.__setattr__(self, k, v)  # noqa: E731 (frozen dataclass)
        set_("params", _vec(self.params, pr.np_, "params"))
        set_("q", _vec(self.q, pr.nq, "q", np.zeros(pr.nq)))
        set_("initial_state", _vec(self.initial_state, nx, "initial_state"))
        if not np.all(np.isfinite(self.initial_state)):
            raise ValueError("initial_state must be finite")
        set_("initial_lower", _vec(self.initial_lower, nx, "initial_lower", self.initial_state))
        set_("initial_upper", _vec(self.initial_upper, nx, "initial_upper", self.initial_state))
        if np.any((self.initial_state < self.initial_lower) | (self.initial_state > self.initial_upper)):
            raise ValueError("initial_state must lie within initial_lower/upper")
        for lo, hi, n, default in (("control_lower", "control_upper", nu, None),
                                   ("static_lower", "static_upper", pr.n_static, np.inf),
                                   ("state_lower", "state_upper", nx, np.inf),
                                   ("final_lower", "final_upper", nx, np.inf),
                                   ("terminal_lower", "terminal_upper", pr.n_terminal, 0.0),
                                   ("path_lower", "path_upper", pr.n_path, np.inf)):
            set_(lo, _vec(getattr(self, lo), n, lo, None if default is None else -default))
            set_(hi, _vec(getattr(self, hi), n, hi, default))
            bad = np.flatnonzero(getattr(self, lo) > getattr(self, hi))
            if bad.size:
                i = int(bad[0])
                raise ValueError(f"{lo}[{i}] = {getattr(self, lo)[i]} exceeds {hi}[{i}] = "
                                 f"{getattr(self, hi)[i]}")
        if not (0 < self.tf_lower <= self.tf_upper and np.isfinite(self.tf_upper)):
            raise ValueError(f"final-time bounds must satisfy 0 < tf_lower <= tf_upper < inf, "
                             f"got [{self.tf_lower}, {self.tf_upper}]")
        for name, n in (("state_scale", nx), ("control_scale", nu), ("terminal_scale", pr.n_terminal),
                        ("path_scale", pr.n_path), ("static_scale", pr.n_static)):
            arr = _vec(getattr(self, name), n, name, 1.0)
            if np.any(~(arr > 0)) or not np.all(np.isfinite(arr)):
                raise ValueError(f"{name} must be positive and finite, got {arr}")
            set_(name, arr)
        for name in ("time_scale", "objective_scale"):
            if not (np.isfinite(getattr(self, name)) and getattr(self, name) > 0):
                raise ValueError(f"{name} must be positive and finite, got {getattr(self, name)}")

    def nlp_parameters(self) -> np.ndarray:
        """The NLP parameter vector: p, q, scales (layout of :class:`MultipleShooting`)."""
        return np.concatenate([self.params, self.q, self.state_scale, self.control_scale,
                               [self.time_scale, self.objective_scale], self.terminal_scale,
                               self.path_scale, self.static_scale])

    @property
    def static_guess(self) -> np.ndarray:
        """Initial guess of the static parameters: the tail of ``params``."""
        ns = self.problem.n_static
        return self.params[self.params.size - ns:]

    def with_static(self, static) -> tuple[np.ndarray, np.ndarray]:
        """(p, q) with their tails replaced by the static parameters' values."""
        ns = self.problem.n_static
        if ns == 0:
            return self.params, self.q
        return (np.concatenate([self.params[:-ns], static]), np.concatenate([self.q[:-ns], static]))


@dataclass(frozen=True)
class Guess:
    """An initial guess on any time grid: resampled onto the solver's grid.

    ``t`` (K,) increasing from 0 to ``tf``, ``x`` (K, nx), ``u`` (M, nu) with M = K
    (sampled at ``t``) or M = K - 1 (piecewise constant on the intervals of ``t``).
    """

    t: np.ndarray
    x: np.ndarray
    u: np.ndarray

    def __post_init__(self) -> None:
        t = np.asarray(self.t, dtype=float).ravel()
        x = np.atleast_2d(np.asarray(self.x, dtype=float))
        u = np.asarray(self.u, dtype=float)
        u = u.reshape(len(u), -1)
        if t.size < 2 or np.any(np.diff(t) < 0) or t[-1] <= t[0]:
            raise ValueError("guess times t must increase, with at least two samples")
        if x.shape[0] != t.size:
            raise ValueError(f"guess x must have one row per time sample ({t.size}), got {x.shape[0]}")
        if u.shape[0] not in (t.size, t.size - 1):
            raise ValueError(f"guess u must have {t.size} or {t.size - 1} rows, got {u.shape[0]}")
        if not (np.all(np.isfinite(x)) and np.all(np.isfinite(u))):
            raise ValueError("guess must be finite")
        for k, v in (("t", t - t[0]), ("x", x), ("u", u)):
            object.__setattr__(self, k, v)

    @property
    def tf(self) -> float:
        return float(self.t[-1])

    def on_grid(self, n: int) -> tuple[np.ndarray, np.ndarray]:
        """States at the n + 1 nodes and controls at the n interval midpoints."""
        tau = np.linspace(0.0, 1.0, n + 1)
        s = self.t / self.t[-1]
        x = np.column_stack([np.interp(tau, s, col) for col in self.x.T])
        mid = 0.5 * (tau[1:] + tau[:-1])
        if self.u.shape[0] == self.t.size:
            u = np.column_stack([np.interp(mid, s, col) for col in self.u.T])
        else:
            idx = np.clip(np.searchsorted(s, mid, side="right") - 1, 0, len(self.u) - 1)
            u = self.u[idx]
        return x, u
