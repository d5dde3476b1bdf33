"""Exact constraint Jacobian and Lagrangian Hessian of a multiple-shooting NLP from per-interval blocks.

The continuity constraints ``g_k = c(z_k) - x_{k+1}`` (scaled, :mod:`ocp.shooting`)
depend on the few decision variables ``z_k`` of interval k (its state and control,
the final time, the static parameters) and linearly on ``x_{k+1}``.  So

* the continuity Jacobian is N blocks ``dc/dz (z_k)`` and a -1 at each ``x_{k+1}``;
* the Lagrangian's Hessian is the sum over k of the blocks ``d2 (lam_k^T c)/dz2 (z_k)``
  placed at the rows and columns of ``z_k`` (entries on the final time and static
  parameters add up over k), plus the Hessian of the rest (objective, terminal and
  path constraints: no integrator), which CasADi forms as usual.

The blocks are two small SX functions of one interval, mapped over the N intervals
and scattered into the sparse matrices by constant index maps.  CasADi's own Hessian
of the mapped NLP takes one forward-over-reverse sweep through the whole map per
colour of the Hessian's sparsity (7 at nx = 5): measured on the N = 200 tether OCP,
the blocks are 2-4x cheaper to evaluate in the virtual machine (Hessian 3.4 ms
against 7-13 ms, Jacobian 0.8 against 2.5 ms) and build in milliseconds; their code
is small and independent of N, so compiling it (``native``) takes 1-2.5 s once per
machine, not 4.5-6 s per N, and cuts them to 0.3 ms each.  The derivatives are the
same exact ones, equal to rounding.
"""

from __future__ import annotations

from dataclasses import dataclass
from functools import lru_cache

import casadi as ca
import numpy as np

from ocp.integrators import rk4
from ocp.jit import compiled
from ocp.problem import OptimalControlProblem, split_parameters


@dataclass(frozen=True)
class Blocks:
    """``jac_g`` and ``hess_lag`` in ``nlpsol``'s signatures, and what compiling the blocks cost (s)."""

    jac_g: ca.Function
    hess_lag: ca.Function
    compile_time_s: float
    block_functions: tuple


@lru_cache(maxsize=None)
def interval_map(f: ca.Function, integrator: str, substeps: int, cvodes_tol: float) -> ca.Function:
    """F(x0, u, p, h) -> xf for one interval (``substeps`` RK4 steps, SX, or CVODES at ``cvodes_tol``,
    MX), built once."""
    if integrator == "rk4":
        step = rk4(f, substeps)
        x0, u, p, h = (ca.SX.sym(n, step.size1_in(i)) for i, n in enumerate(("x0", "u", "p", "h")))
        return ca.Function(f"interval_{step.name()}", [x0, u, p, h], [step(x0, u, p, h)[0]],
                           ["x0", "u", "p", "h"], ["xf"])
    nx, nu, n_p = (f.size1_in(i) for i in range(3))
    x, u, p, h = ca.MX.sym("x", nx), ca.MX.sym("u", nu), ca.MX.sym("p", n_p), ca.MX.sym("h")
    dae = {"x": x, "p": ca.vertcat(u, p, h), "ode": h * f(x, u, p)}
    integ = ca.integrator(f"cvodes_{f.name()}", "cvodes", dae, 0.0, 1.0,
                          {"reltol": cvodes_tol, "abstol": cvodes_tol})
    x0 = ca.MX.sym("x0", nx)
    xf = integ(x0=x0, p=ca.vertcat(u, p, h))["xf"]
    return ca.Function(f"interval_cvodes_{f.name()}", [x0, u, p, h], [xf], ["x0", "u", "p", "h"], ["xf"])


@lru_cache(maxsize=None)
def continuity(pr: OptimalControlProblem, integrator: str, substeps: int, cvodes_tol: float) -> ca.Function:
    """c(z, (P, 1/N)) = F(x x_scale, u u_scale, p, t_f t_scale / N) / x_scale of one interval, with
    z = (x, u, t_f, s) scaled: continuity is c(z_k, .) = x_{k+1} (SX for rk4, MX for CVODES).  One
    function for every N, and so are its blocks."""
    sym = ca.SX if integrator == "rk4" else ca.MX
    nx, nu = pr.nx, pr.nu
    z, par = sym.sym("z", nx + nu + 1 + pr.n_static), sym.sym("P", pr.n_parameters + 1)
    p, _, xs, us, ts = split_parameters(par, z[nx + nu + 1:], pr)[:5]
    xf = interval_map(pr.dynamics, integrator, substeps, cvodes_tol)(z[:nx] * xs, z[nx:nx + nu] * us, p,
                                                                      z[nx + nu] * ts * par[-1])
    return ca.Function(f"continuity_{pr.dynamics.name()}", [z, par], [xf / xs], ["z", "P"], ["c"])


def lagrangian_gradient(nlp: dict, g_ad: ca.MX) -> ca.Function:
    """nlpsol's ``nlp_grad`` (f, g, and the gradients in x and p of ``lam_f f + lam_g^T g``), with the
    derivatives taken through ``g_ad``, an expression equal to ``nlp["g"]`` that CasADi can
    differentiate.  When g calls compiled code (an external function without derivatives) nlpsol
    cannot build this function itself, though it builds it even when it never calls it (``calc_lam_p``
    off): it is given in nlpsol's ``cache`` option."""
    w, par = nlp["x"], nlp["p"]
    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g_ad.size1())
    gamma = lam_f * nlp["f"] + ca.dot(lam_g, g_ad)
    return ca.Function("nlp_grad", [w, par, lam_f, lam_g],
                       [nlp["f"], nlp["g"], ca.gradient(gamma, w), ca.gradient(gamma, par)],
                       ["x", "p", "lam_f", "lam_g"], ["f", "g", "grad_gamma_x", "grad_gamma_p"])


def _scatter(values: ca.MX, rows: np.ndarray, cols: np.ndarray, shape: tuple) -> ca.MX:
    """The sparse matrix with ``values`` at (rows, cols), duplicate entries summed."""
    keys = cols.astype(np.int64) * shape[0] + rows
    unique, where = np.unique(keys, return_inverse=True)  # sorted keys: column-major (CCS) order
    sp = ca.Sparsity.triplet(shape[0], shape[1], (unique % shape[0]).tolist(), (unique // shape[0]).tolist())
    if unique.size == keys.size:
        order = np.empty_like(where)
        order[where] = np.arange(where.size)
        return ca.MX(sp, values[order.tolist()])
    add = ca.DM.triplet(where.tolist(), list(range(where.size)), [1.0] * where.size, unique.size, where.size)
    return ca.MX(sp, ca.mtimes(add, values))


@lru_cache(maxsize=None)
def _block_functions(c: ca.Function) -> tuple:
    """([jacobian block, upper Hessian block], their sparsities) of ``c(z, p)``; each block returns its
    nonzeros."""
    zs, ps = ca.SX.sym("z", c.size1_in(0)), ca.SX.sym("p", c.size1_in(1))
    lam = ca.SX.sym("lam", c.size1_out(0))
    out = c(zs, ps)
    jac = ca.jacobian(out, zs)
    hess = ca.triu(ca.hessian(ca.dot(lam, out), zs)[0])
    fns = [ca.Function(f"{c.name()}_jac", [zs, ps], [ca.cse(jac.nz[:])]),  # cse: 10% fewer operations
           ca.Function(f"{c.name()}_hess", [zs, ps, lam], [ca.cse(hess.nz[:])])]
    return fns, jac.sparsity(), hess.sparsity()


def block_derivatives(c: ca.Function, z: ca.MX, c_par: ca.MX, z_index: np.ndarray, next_index: np.ndarray,
                      nlp: dict, n_rest: int, native: bool, g_value: ca.MX | None = None) -> Blocks:
    """Derivatives of ``nlp`` (``x``, ``p``, ``f``, ``g``) whose first rows are ``c(z_k, c_par) - x_{k+1}``.

    ``c(z, c_par)``: one interval's scaled constraint (SX); ``z`` (nz, N): its arguments in the
    NLP, ``c_par`` the parameters shared by all intervals; ``z_index`` (nz, N) and
    ``next_index`` (nx, N): positions of ``z_k`` and ``x_{k+1}`` in the decision vector; the
    last ``n_rest`` rows of ``g`` are the rest (any constraints).  ``g_value``: the expression of
    g that ``jac_g`` returns (default ``nlp["g"]``; one calling compiled code, equal to it).
    """
    w, par, g = nlp["x"], nlp["p"], nlp["g"]
    nz, n = z_index.shape
    nx = next_index.shape[0]
    fns, jac_sp, hess_sp = _block_functions(c)
    compile_time = 0.0
    if native:
        built = [compiled(f) for f in fns]
        fns, compile_time = [b.function for b in built], sum(b.compile_time_s for b in built)
    par_n = ca.repmat(c_par, 1, n)
    k = np.arange(n)

    jr, jc = (np.asarray(v) for v in jac_sp.get_triplet())
    rows = np.concatenate([(k[:, None] * nx + jr).ravel(), (k[:, None] * nx + np.arange(nx)).ravel()])
    cols = np.concatenate([z_index[jc, :].T.ravel(), next_index.T.ravel()])
    vals = ca.vertcat(ca.vec(fns[0].map(n)(z, par_n)), -ca.DM.ones(n * nx))
    jac_g = _scatter(vals, rows, cols, (n * nx, w.size1()))
    if n_rest:
        jac_g = ca.vertcat(jac_g, ca.jacobian(g[n * nx:], w))

    lam_f, lam_g = ca.MX.sym("lam_f"), ca.MX.sym("lam_g", g.size1())
    hr, hc = (np.asarray(v) for v in hess_sp.get_triplet())
    lam_k = ca.reshape(lam_g[:n * nx], nx, n)
    h_rows, h_cols = z_index[hr, :].T.ravel(), z_index[hc, :].T.ravel()
    if np.any(h_rows > h_cols):
        raise ValueError("z_index must increase along z (the upper triangle maps to the upper triangle)")
    hess_lag = _scatter(ca.vec(fns[1].map(n)(z, par_n, lam_k)), h_rows, h_cols, (w.size1(),) * 2)
    rest = lam_f * nlp["f"] + (ca.dot(lam_g[n * nx:], g[n * nx:]) if n_rest else 0)
    rest_h = ca.triu(ca.hessian(rest, w)[0])
    if rest_h.nnz():
        hess_lag = hess_lag + rest_h
    return Blocks(
        jac_g=ca.Function("nlp_jac_g", [w, par], [g if g_value is None else g_value, jac_g], ["x", "p"],
                          ["g", "jac_g_x"]),
        hess_lag=ca.Function("nlp_hess_l", [w, par, lam_f, lam_g], [hess_lag],
                             ["x", "p", "lam_f", "lam_g"], ["triu_hess_gamma_x_x"]),
        compile_time_s=compile_time, block_functions=tuple(fns))
