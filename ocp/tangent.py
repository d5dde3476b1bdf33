"""Fixed-step RK4 that carries its forward sensitivities: Newton's Jacobian in one pass of the steps.

For a chain of integrations whose inputs depend on unknowns ``z`` (the relay BVP's stage durations
and tensions), Newton needs the end states and dx/dz.  Differentiating the chain afterwards
(``casadi.jacobian`` of a mapaccum of RK4 steps) evaluates every step twice, once for the states and
once inside its forward derivative, and seeds all of z into every stage.  Here one step function
returns both the step of :func:`ocp.integrators.rk4`,

.. math::

    x_{k+1} = \\Phi(x_k, u, p, h),

and its tangent, the same map differentiated (exact to rounding: the derivative of the discrete
RK4 map, not of the ODE),

.. math::

    S_{k+1} = \\frac{\\partial\\Phi}{\\partial x} S_k + \\frac{\\partial\\Phi}{\\partial u} U
              + \\frac{\\partial\\Phi}{\\partial h} H,
    \\qquad S = \\frac{dx}{dz},\\ U = \\frac{du}{dz},\\ H = \\frac{dh}{dz},

with common subexpressions shared (each sin and cos once per stage of RK4).  The seeds are sparse:
only the columns of z a stage depends on are carried (the relay's first stage depends on its
duration alone), and only the entries of u that the dynamics read.

:class:`TangentChain` is the ``integrator`` hook of a symbolic chain (``(f, steps) -> F(x0, u, p,
duration) -> (xf, X)``, as :func:`ocp.problems.laws.flight` calls it): each end state it returns is a
placeholder symbol whose derivative it knows, so any algebra between the stages is differentiated by
CasADi on its own (cheap) and the integrations are not differentiated again.  :meth:`~TangentChain.
derivative` gives d(expression)/dz; :meth:`~TangentChain.close` puts the integrations back in place
of the placeholders.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

from ocp.integrators import rk4


def _key(sp: ca.Sparsity) -> tuple:
    """A sparsity pattern as a hashable tuple (size and compressed columns)."""
    return sp.size1(), sp.size2(), tuple(sp.colind()), tuple(sp.row())


def _pattern(key: tuple) -> ca.Sparsity:
    return ca.Sparsity(key[0], key[1], list(key[2]), list(key[3]))


@lru_cache(maxsize=None)
def rk4_tangent(f: ca.Function, steps: int, s_key: tuple, u_key: tuple, d_key: tuple
                ) -> tuple[ca.Function, tuple]:
    """``steps`` RK4 steps of ``xdot = f(x, u, p)`` over a duration, with the tangent.

    Returns ``(F, pattern)``: ``F(x0, S0, u, U, p, duration, D) -> (xf, Sf, X)`` with ``S0 = dx0/dz``,
    ``U = du/dz``, ``D = d(duration)/dz`` (patterns given by the keys, :func:`_key`), ``Sf = dxf/dz``
    and ``X`` the ``steps + 1`` states, columns in time order (as :func:`ocp.integrators.rk4`);
    ``pattern`` is the sparsity of S, the seeds' closed under one step (``S0`` is given in it).
    A mapaccum of one step: the generated code does not grow with ``steps``."""
    one = rk4(f, 1)
    nx, nu, n_p = (f.size1_in(i) for i in range(3))
    x, u, p, h = ca.SX.sym("x", nx), ca.SX.sym("u", nu), ca.SX.sym("p", n_p), ca.SX.sym("h")
    U, H = ca.SX.sym("U", _pattern(u_key)), ca.SX.sym("H", _pattern(d_key))
    xn = one(x, u, p, h)[0]
    pattern = _pattern(s_key)
    while True:  # the pattern of S: the seeds', grown until one step keeps it
        S = ca.SX.sym("S", pattern)
        Sn = ca.sparsify(ca.jtimes(xn, ca.vertcat(x, u, h), ca.vertcat(S, U, H)))  # drop the known zeros
        grown = pattern + Sn.sparsity()
        if grown.nnz() == pattern.nnz():
            break
        pattern = grown
    xn, Sn = ca.cse([xn, ca.project(Sn, pattern)])
    step = ca.Function(f"rk4t_step_{f.name()}", [x, S, u, U, p, h, H], [xn, Sn])
    chain = step.mapaccum(f"rk4t_chain_{f.name()}_{steps}", steps, [0, 1], [0, 1])
    x0, S0 = ca.MX.sym("x0", nx), ca.MX.sym("S0", pattern)
    um, Um, pm = ca.MX.sym("u", nu), ca.MX.sym("U", _pattern(u_key)), ca.MX.sym("p", n_p)
    d, D = ca.MX.sym("d"), ca.MX.sym("D", _pattern(d_key))
    X, S_all = chain(x0, S0, um, Um, pm, d / steps, D / steps)
    nz = pattern.size2()
    F = ca.Function(f"rk4t_{f.name()}_{steps}", [x0, S0, um, Um, pm, d, D],
                    [X[:, -1], S_all[:, -nz:], ca.horzcat(x0, X)],
                    ["x0", "S0", "u", "U", "p", "duration", "D"], ["xf", "Sf", "X"])
    return F, _key(pattern)


class TangentChain:
    """The integrator hook of a chain in the MX unknowns ``z``, carrying dx/dz through each integration.

    Each call ``chain(f, steps)(x0, u, p, duration)`` integrates with :func:`rk4_tangent` and returns
    ``(placeholder, X)``: the end state as a new symbol (its value and derivative kept here) and the
    trajectory.  Build the chain's outputs from them, differentiate with :meth:`derivative`, then
    :meth:`close` every output at once."""

    def __init__(self, z: ca.MX):
        self.z = z
        self._symbols: list[ca.MX] = []
        self._values: list[ca.MX] = []
        self._tangents: list[ca.MX] = []

    def derivative(self, expr) -> ca.MX:
        """d(expr)/dz, through the placeholders of the integrations so far."""
        expr = ca.MX(expr)
        total = ca.jacobian(expr, self.z)
        for symbol, tangent in zip(self._symbols, self._tangents):
            if ca.depends_on(expr, symbol):
                total = total + ca.mtimes(ca.jacobian(expr, symbol), tangent)
        return total

    def __call__(self, f: ca.Function, steps: int):
        nu = f.size1_in(1)
        reads = ca.Sparsity.triplet(nu, self.z.numel(), *_rows_read(f, self.z.numel()))

        def integrate(x0, u, p, duration):
            u = ca.MX(u) if ca.MX(u).numel() == nu else ca.repmat(ca.MX(u), nu, 1)  # a scalar: every entry
            S0, D = self.derivative(x0), self.derivative(duration)
            U = self.derivative(u)
            U = ca.project(U, U.sparsity().intersect(reads))  # the entries f never reads carry nothing
            F, pattern = rk4_tangent(f, steps, _key(S0.sparsity()), _key(U.sparsity()), _key(D.sparsity()))
            xf, Sf, X = F(x0, ca.project(S0, _pattern(pattern)), u, U, p, duration, D)
            symbol = ca.MX.sym(f"x_end_{len(self._symbols)}", xf.numel())
            self._symbols.append(symbol)
            self._values.append(xf)
            self._tangents.append(Sf)
            return symbol, X

        return integrate

    def close(self, outputs: list) -> list:
        """``outputs`` with every placeholder replaced by its integration, in order (each replacement
        may hold the earlier placeholders), nodes shared (``graph_substitute``: one call per stage)."""
        outputs, values = list(outputs), list(self._values)
        for i, symbol in enumerate(self._symbols):
            done = ca.graph_substitute(outputs + values[i + 1:], [symbol], [values[i]])
            outputs, values[i + 1:] = done[:len(outputs)], done[len(outputs):]
        return outputs


def _rows_read(f: ca.Function, nz: int) -> tuple[list, list]:
    """(rows, columns) of every entry of an nu x nz seed that ``f``'s right-hand side reads."""
    used = sorted(set(f.jac_sparsity(0, 1).get_col()))
    return [r for r in used for _ in range(nz)], [c for _ in used for c in range(nz)]
