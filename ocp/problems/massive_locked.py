"""The massive tether plant's compiled block after the final lock: the locked swing to the cut.

After the final lock (:mod:`ocp.problems.massive_step`, event 1) the only discrete event left is the cut:
the active beads k, the exit segment's unstretched length l0 and every body's mass are fixed, the brake
holds (no law acts), no bead is born and nothing pays out (no recoil, no paying rod).  This block flies
that phase with the same drift-kick-drift leapfrog (:func:`~ocp.problems.massive_step.leapfrog_step`) and
the same Strang split of J2 and drag (the kick of :func:`~ocp.problems.massive_step.functions`), on the
fast right-hand side of :func:`models.massive.rhs` at ``locked = 1`` written for a fixed chain:

    T_i = max(0, k_i (d_i - l_i) + c_i d_i') while d_i > l_i, else 0    (every non-stowed segment),
    a_j = -mu r_j / |r_j|^3 + (T_j e_j - T_{j-1} e_{j-1}) / m_j          (the beads and the capsule),
    a_0 = -mu r_0 / |r_0|^3 + (the forces on the base and the stowed beads) / m_0,  stowed: a_0,

with ``l_i`` (l_seg, or l0 for the exit segment), ``k_i = EA / l_i``, ``c_i = 2 zeta sqrt(k_i mu_i)`` and
the masses :func:`models.massive.body_masses` computed once per block call (:func:`_constants`), not every
step: 2946 operations a step against the general step's 5993 (``n_instructions()``, 20 beads, the
dispersion's law).  Its step ``h_locked`` (the step's parameter of that name) is
:func:`~ocp.problems.massive_step.step_size` at the exit segment's actual length
(:func:`ocp.problems.massive_advance.advance` sets it at the switch), not at its shortest.  The cut: where
the base-to-capsule chord passes the local vertical of the centre of mass
(:func:`models.massive.swing_angle`, with the fixed masses), as in the general step.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from models import massive
from models.massive import P
from ocp.jit import compiled
from ocp.problems.massive_step import AUX, BLOCK, EXTRA, SLOW_STEPS, functions, layout


def _constants(n: int, x, k, p):
    """(rest lengths, stiffnesses, damping coefficients of the N + 1 segments; inverse masses of the
    bodies (0 on stowed beads); the stowed mask; the mass fractions) of the locked line, one row each."""
    m = massive.body_masses(n, x, k, 1.0, p)
    active, _, exit_seg, elastic = massive.masks(n, k)
    on = elastic + exit_seg
    lu = elastic * p[P["l_seg"]] + exit_seg * x[-1] + (1 - on)
    stiff = on * p[P["EA"]] / lu
    m_in = ca.fmax(elastic * m[:-1] + (1 - elastic) * m[0], 1e-9)  # the exit's inner end rides with the base
    m_out = ca.fmax(m[1:], 1e-9)
    damping = 2 * p[P["zeta"]] * ca.sqrt(stiff * m_in * m_out / (m_in + m_out))
    stowed = ca.horzcat(0, 1 - active, 0)
    return ca.vertcat(ca.horzcat(lu, 0), ca.horzcat(stiff, 0), ca.horzcat(damping, 0),
                      (1 - stowed) / (m + stowed), stowed, m / ca.sum2(m))


@lru_cache(maxsize=None)
def step_function(n: int, nq: int) -> ca.Function:
    """``step(X, C, pa) -> X``: one locked leapfrog step of ``h_locked`` s on the step state X of
    :func:`~ocp.problems.massive_step.layout` (the physical state, AUX, the last rate), C the block's
    constants (:func:`_constants`)."""
    nphys, nx, npa = layout(n, nq)
    b, npl = n + 2, len(massive.PARAM_NAMES)
    X, C, pa = ca.SX.sym("X", nx), ca.SX.sym("C", 6, b), ca.SX.sym("pa", npa)
    p = pa[:npl]
    h, cut_on = pa[npl + nq + EXTRA.index("h_locked")], pa[npl + nq + EXTRA.index("cut_on")]
    lu, stiff, damping = C[0, :-1], C[1, :-1], C[2, :-1]
    inv_m, stowed, weight = C[3, :], C[4, :], C[5, :]
    at = nphys + len(AUX)
    aux = dict(zip(AUX, ca.vertsplit(X[nphys:at])))
    nrate = 3 * b + 1
    rate0 = X[at:at + nrate]
    done = aux["done"]
    he = h * (1 - done)
    pos, vel = massive.unpack(n, X[:nphys])
    # drift, then the forces at the half step (velocities predicted from the last step's rate)
    q_m = pos + he / 2 * vel
    u_p = vel + he / 2 * ca.reshape(rate0[:3 * b], 3, b)
    d, dv = q_m[:, 1:] - q_m[:, :-1], u_p[:, 1:] - u_p[:, :-1]
    length = ca.sqrt(ca.sum1(d**2) + 1e-12)
    e = d * ca.repmat(1 / length, 3, 1)
    tension = ca.if_else(length > lu, ca.fmax(0, stiff * (length - lu) + damping * ca.sum1(e * dv)), 0)
    pull = e * ca.repmat(tension, 3, 1)
    force = ca.horzcat(pull, ca.DM.zeros(3, 1)) - ca.horzcat(ca.DM.zeros(3, 1), pull)
    r2 = ca.sum1(q_m**2)
    g = q_m * ca.repmat(-p[P["mu"]] / (r2 * ca.sqrt(r2)), 3, 1)
    base_side = stowed + ca.horzcat(1, ca.DM.zeros(1, b - 1))
    a_base = g[:, 0] + ca.sum2(force * ca.repmat(base_side, 3, 1)) * inv_m[0]
    acc = ca.repmat(1 - stowed, 3, 1) * (g + force * ca.repmat(inv_m, 3, 1)) + a_base @ stowed
    acc[:, 0] = a_base
    u1 = vel + he * acc
    q1 = q_m + he / 2 * u1
    # the cut: the chord passes the centre of mass's local vertical (models.massive.swing_angle)
    r_cm, v_cm = ca.sum2(q1 * ca.repmat(weight, 3, 1)), ca.sum2(u1 * ca.repmat(weight, 3, 1))
    xh = r_cm / ca.norm_2(r_cm)
    vt = v_cm - xh * ca.dot(v_cm, xh)
    rho = q1[:, -1] - q1[:, 0]
    theta = ca.atan2(-ca.dot(rho, vt / ca.norm_2(vt)), -ca.dot(rho, xh))
    cross = (1 - done) * cut_on * (aux["th_prev"] * theta <= 0)
    new = {**aux, "t": aux["t"] + he, "done": done + cross,
           "peak_T": ca.if_else(done, aux["peak_T"], ca.fmax(aux["peak_T"], ca.mmax(tension))),
           "th_a": ca.if_else(cross, aux["th_prev"], aux["th_a"]),
           "th_b": ca.if_else(cross, theta, aux["th_b"]),
           "th_prev": theta}
    x1 = ca.vertcat(ca.reshape(q1, 3 * b, 1), ca.reshape(u1, 3 * b, 1), X[nphys - 1])
    out = ca.vertcat(x1, *[new[a] for a in AUX], ca.reshape(acc, 3 * b, 1), 0)
    return ca.Function("massive_locked_step", [X, C, pa], [out], {"cse": True})


@lru_cache(maxsize=None)
def _compiled_block(n: int, law: ca.Function, atmosphere: tuple):
    """The compiled locked block of :data:`~ocp.problems.massive_step.BLOCK` steps on one column: the
    constants once, then BLOCK / SLOW_STEPS times SLOW_STEPS / 2 steps, the slow kick, SLOW_STEPS / 2
    steps (Strang's splitting, as the general block)."""
    nq = law.size1_in(3)
    kick, step = functions(n, law, atmosphere)[2], step_function(n, nq)
    nphys, nx, npa = layout(n, nq)
    npl = len(massive.PARAM_NAMES)
    xs, ks, ps = ca.SX.sym("x", nphys), ca.SX.sym("k"), ca.SX.sym("p", npl)
    constants = ca.Function("massive_locked_constants", [xs, ks, ps], [_constants(n, xs, ks, ps)])
    X, pa = ca.MX.sym("X", nx), ca.MX.sym("pa", npa)
    C = ca.MX.sym("C", 6, n + 2)
    half = step.mapaccum("massive_locked_half", SLOW_STEPS // 2)
    mid = half(X, C, pa)[:, -1]
    split = ca.Function("massive_locked_split", [X, C, pa],
                        [half(kick(mid, pa, mid[nphys + AUX.index("done")]), C, pa)[:, -1]])
    chain = split.mapaccum("massive_locked_chain", BLOCK // SLOW_STEPS)
    fn = ca.Function(f"massive_locked_block_{n}_{law.name()}", [X, pa],
                     [chain(X, constants(X[:nphys], X[nphys + AUX.index("k")], pa[:npl]), pa)[:, -1]])
    return compiled(fn)


@lru_cache(maxsize=None)
def block(n: int, law: ca.Function, atmosphere: tuple, batch: int = 1, threads: int = 1) -> ca.Function:
    """The compiled locked block mapped over ``batch`` columns (threads), as
    :func:`ocp.problems.massive_step.block`."""
    out = _compiled_block(n, law, atmosphere).function
    return out.map(batch, "thread", min(threads, batch)) if batch > 1 else out


@lru_cache(maxsize=None)
def lock_swing(n: int, law: ca.Function, atmosphere: tuple) -> ca.Function:
    """``(phys, t, k, pa) -> (theta, theta')``: the swing angle of the locked line
    (:func:`models.massive.swing_angle`, rad) and its time derivative along the whole plant's motion
    (:func:`~ocp.problems.massive_step.functions`' ode), rad/s: theta_K and the swing rate at the lock, from
    the state the lock left."""
    ode = functions(n, law, atmosphere)[0]
    nphys, _, npa = layout(n, law.size1_in(3))
    phys, t, k, pa = ca.SX.sym("x", nphys), ca.SX.sym("t"), ca.SX.sym("k"), ca.SX.sym("pa", npa)
    theta = massive.swing_angle(n, phys, k, 1.0, pa[:len(massive.PARAM_NAMES)])
    rate = ca.jtimes(theta, phys, ode(phys, t, k, 1.0, pa))
    return ca.Function("massive_lock_swing", [phys, t, k, pa], [theta, rate])


def is_locked(X: np.ndarray, nphys: int) -> np.ndarray:
    """Which columns of step states X fly the locked block: the final lock made, no cut yet."""
    aux = {a: X[nphys + i] for i, a in enumerate(AUX)}
    return (aux["locked"] > 0.5) & (aux["stage"] > 1.5) & (aux["done"] < 0.5)
