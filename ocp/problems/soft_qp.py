"""A small QP with soft rows, solved by a fixed number of interior-point iterations written in CasADi.

The problem (:func:`solve`), for ``v`` (n) and one slack ``s_i >= 0`` per row of ``A`` (m):

    min 1/2 v'Hv + g'v + SLACK_WEIGHT sum(s) + SLACK_QUADRATIC/2 s's
    s.t.  A_i v + s_i >= lower_i  (i in the lower rows),   A_i v - s_i <= upper_i  (i in the upper rows),
          s >= 0,   lbx <= v <= ubx.

The rows are soft (an exact penalty), so the QP is feasible for any data.  It is solved by
:data:`QP_ITERATIONS` Mehrotra predictor-corrector iterations of a primal-dual interior point
(:func:`ipm_iteration`): a fixed count, no branch and no solver status, so a compiled function that calls it
cannot abort (a failed ``conic`` call aborts a whole generated C function, daqp's included).

Each iteration solves the symmetric quasi-definite augmented system ``[[Q, G'], [G, -W/Lam]]`` (``G`` the
inequality rows, ``W`` and ``Lam`` their slacks and multipliers) reduced exactly: the unit rows' multipliers
(the slacks' and the box's) are eliminated, which adds a diagonal ``lam / w`` to ``Q``, and one LDL'
factorisation (:func:`ldl_solver`: the slacks, then ``v``, then the soft rows' multipliers, without pivoting,
which a quasi-definite matrix allows in any order) serves the predictor and the corrector.  Written entry by
entry in SX, so the structure's zeros cost nothing: 16.7k operations per iteration for n = m = 13 (the RTI
NMPC's).  A compiled RTI re-plan (30 iterations and the linearisation) took 185 us CPU against 1355 us with
CasADi's sparse ``ldl`` on the 79 x 79 system called twice per iteration (load 9.5; the per-sample cost is
``benchmarks/bench_closed_loop.py``'s).  The normal equations ``Q + G' (Lam/W) G`` would be cheaper still,
but they lose their precision as the barrier closes (answers 0.2 off in the unit box on 461 re-plans at 3x
the errors).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca

QP_ITERATIONS = 30
"""Interior-point iterations of each QP.  On 751 re-plans of the RTI NMPC (5 samples each at 400 km with the
1-sigma errors and at 500 km with 3x them; a work script, not in the project: ``tests/test_nmpc_rti_qp.py``
checks one sample's against qpOASES) the answers are within 2e-9 of 60
iterations of a pivoted dense solve (the step's units: Tmax, 1 / w); with 26 iterations one re-plan is 5e-3
off, with 24 one is 0.12 off (the objective is flat in the null space of the residuals' Jacobian, so the
answer there needs mu far below its curvature, 1e-6 of H's largest entry)."""
MU_FLOOR = 1e-13
"""The complementarity target never goes below this (the objective's units over H's scale)."""
KKT_REGULARISATION = 1e-10
"""Added to the augmented system's ``W / Lam`` block (a strictly quasi-definite system): at an active row
``w / lam`` reaches 1e-17; so the eliminated rows add at most 1e10 to Q's diagonal."""
SLACK_WEIGHT = 1e4
"""Exact-penalty weight of each row's slack, per row unit; ``SLACK_QUADRATIC`` keeps the QP strictly
convex."""
SLACK_QUADRATIC = 1.0


def ldl_solver(K: list, order: list):
    """``solve(b)`` for the symmetric SX matrix ``K`` (lists of entries): its LDL' factorisation in the pivot
    ``order``, without pivoting (a quasi-definite matrix has one for every order), written out entry by entry
    so that CasADi drops the structural zeros' operations."""
    n = len(order)
    a = [[K[i][j] for j in order] for i in order]
    L, U, D = [[ca.SX(0)] * n for _ in range(n)], [[ca.SX(0)] * n for _ in range(n)], []  # U = L D
    for j in range(n):
        D.append(a[j][j] - sum((U[j][k] * L[j][k] for k in range(j) if not L[j][k].is_zero()), 0))
        for i in range(j + 1, n):
            v = ca.SX(a[i][j] - sum((U[i][k] * L[j][k] for k in range(j)
                                     if not (L[i][k].is_zero() or L[j][k].is_zero())), 0))
            if not v.is_zero():
                U[i][j], L[i][j] = v, v / D[j]

    def solve(b):
        y = [b[i] for i in order]
        for i in range(n):
            y[i] = y[i] - sum((L[i][k] * y[k] for k in range(i) if not L[i][k].is_zero()), 0)
        y = [y[i] / D[i] for i in range(n)]
        for i in reversed(range(n)):
            y[i] = y[i] - sum((L[k][i] * y[k] for k in range(i + 1, n) if not L[k][i].is_zero()), 0)
        out = [None] * n
        for i, j in enumerate(order):
            out[j] = y[i]
        return ca.vertcat(*out)
    return solve


def inequalities(rows, lower_rows: tuple, upper_rows: tuple):
    """G of the QP's ``G (v, s) >= h``: the soft rows (lower, then upper) with their slacks, the slacks' and
    the box's unit rows."""
    nv, m = rows.shape[1], rows.shape[0]
    lo, up, eye = list(lower_rows), list(upper_rows), ca.DM.eye(m)
    return ca.vertcat(ca.horzcat(rows[lo, :], eye[lo, :]), ca.horzcat(-rows[up, :], eye[up, :]),
                      ca.horzcat(ca.DM(m, nv), eye), ca.horzcat(ca.DM.eye(nv), ca.DM(nv, m)),
                      ca.horzcat(-ca.DM.eye(nv), ca.DM(nv, m)))


@lru_cache(maxsize=None)
def ipm_iteration(nv: int, m: int, lower_rows: tuple, upper_rows: tuple) -> ca.Function:
    """One Mehrotra predictor-corrector iteration for ``min 1/2 x'Qx + q'x`` s.t. ``G x >= h``
    (``x = (v, s)``, ``Q = diag(H, diag(qs))``, ``G`` :func:`inequalities` of the normalised rows;
    ``w = G x - h >= 0`` its slacks, ``lam >= 0`` their multipliers; infeasible start):
    (x, w, lam, H, qs, q, rows, h) -> (x, w, lam).
    The direction: module doc.  The step keeps 99 % of the way to the boundary; the complementarity target
    never goes below :data:`MU_FLOOR`.  A non-finite step is not taken."""
    ns = len(lower_rows) + len(upper_rows)
    H, qs, rows = ca.SX.sym("H", nv, nv), ca.SX.sym("qs", m), ca.SX.sym("rows", m, nv)
    G, Q = inequalities(rows, lower_rows, upper_rows), ca.diagcat(H, ca.diag(qs))
    nx, ni = nv + m, G.shape[0]
    x, w, lam, q, h = (ca.SX.sym(k, n) for k, n in (("x", nx), ("w", ni), ("lam", ni), ("q", nx), ("h", ni)))
    rd, rp = Q @ x + q - G.T @ lam, G @ x - w - h
    mu = ca.dot(w, lam) / ni
    d = 1 / (w / lam + KKT_REGULARISATION)  # the unit rows' lam / w
    Gs, Gb, db = G[:ns, :], G[ns:, :], d[ns:]
    K = ca.blockcat([[Q + Gb.T @ ca.diag(db) @ Gb, Gs.T], [Gs, -ca.diag(1 / d[:ns])]])
    solve = ldl_solver([[K[i, j] for j in range(nx + ns)] for i in range(nx + ns)],
                       [*range(nv, nx), *range(nv), *range(nx, nx + ns)])

    def direction(rc):  # lam dw + w dl = rc
        rb = db * (rc[ns:] / lam[ns:] - rp[ns:])
        sol = solve(ca.vertsplit(ca.vertcat(-rd + Gb.T @ rb, rc[:ns] / lam[:ns] - rp[:ns])))
        dx = sol[:nx]
        dw = G @ dx + rp
        return dx, dw, ca.vertcat(-sol[nx:], db * (rc[ns:] / lam[ns:] - dw[ns:]))

    def longest(v, dv):  # the largest step in (0, 1] keeping v + a dv >= 0
        return ca.fmin(1.0, ca.mmin(ca.if_else(dv < 0, -v / dv, ca.inf)))

    dx, dw, dl = direction(-w * lam)  # predictor
    a = ca.fmin(longest(w, dw), longest(lam, dl))
    sigma = ca.fmin((ca.dot(w + a * dw, lam + a * dl) / ni / ca.fmax(mu, MU_FLOOR)) ** 3, 1.0)
    dx, dw, dl = direction(-w * lam + ca.fmax(sigma * mu, MU_FLOOR) - dw * dl)  # corrector
    a = 0.99 * ca.fmin(longest(w, dw), longest(lam, dl))
    new = ca.vertcat(x + a * dx, w + a * dw, lam + a * dl)
    new = ca.if_else(ca.mmin(ca.fabs(new) < ca.inf), new, ca.vertcat(x, w, lam))
    return ca.Function(f"rti_ipm_iteration_{nv}_{m}", [x, w, lam, H, qs, q, rows, h],
                       ca.vertsplit(new, [0, nx, nx + ni, nx + 2 * ni]))


def solve(hess, grad, rows, lower, upper, lbx, ubx, lower_rows: tuple, upper_rows: tuple):
    """The QP of the module doc (MX data), from ``v`` at the box's middle, ``s = 0``, ``w = max(G x -
    h, 1)`` and ``lam = 1``.  Solved normalised: each row and its slack divided by the row's norm (the
    slack's weights multiplied back: the same problem), the objective divided by H's largest diagonal entry.
    Returns (v clipped to its bounds, 0 where the arithmetic broke down; 1 where it is finite)."""
    nv, m = hess.shape[0], rows.shape[0]
    lo, up = list(lower_rows), list(upper_rows)
    norm = ca.fmax(ca.sqrt(ca.sum2(rows**2)), 1e-12)
    rows, lower, upper = rows / norm, lower / norm, upper / norm  # (row i divided by norm[i])
    c = ca.fmax(1.0, ca.mmax(ca.diag(hess)))
    G = inequalities(rows, lower_rows, upper_rows)
    h = ca.vertcat(lower[lo], -upper[up], ca.DM.zeros(m), lbx, -ubx)
    H, qs = hess / c, SLACK_QUADRATIC * norm**2 / c
    q = ca.vertcat(grad, SLACK_WEIGHT * norm) / c
    x = ca.vertcat((lbx + ubx) / 2, ca.DM.zeros(m))
    w, lam = ca.fmax(G @ x - h, 1.0), ca.MX.ones(G.shape[0])
    iteration = ipm_iteration(nv, m, tuple(lower_rows), tuple(upper_rows))
    for _ in range(QP_ITERATIONS):
        x, w, lam = iteration(x, w, lam, H, qs, q, rows, h)
    finite = ca.mmin(ca.fabs(x) < ca.inf)
    return ca.if_else(finite, ca.fmin(ca.fmax(x[:nv], lbx), ubx), 0), finite
