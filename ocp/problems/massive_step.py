"""The compiled step of the massive tether plant (:mod:`models.massive`): RK4, then the discrete maps.

One step: classical RK4 of the plant's SX right-hand side over a fixed step ``h``, then, in this order:

0. release (a law with a hold only): at the hold's end (``hold_s`` after it began) the reel is let go:
   the exit segment is the paying rod again (its unstretched length ``l0`` kept; the half of its line
   that the hold put on the base leaves it, momentum conserved) and the next stage pays out;
1. lock, of one of two kinds:
   - the hold: in the stage before it, where the deployed length (the counter ``l0 + k l_seg``) reaches
     the hold's length, the brake stops the reel for ``hold_s``: the line at rest at the deployer, the
     swing going on;
   - the final lock, in the last stage: at the schedule's lock time, where the payout rate reaches zero
     (a brake cannot reel in) once the line is :data:`ARM_M` longer than where the stage began (r0, or
     the hold's length), or where the reel runs out (:data:`REEL_RESERVE`).  A payout rate reaching
     zero before the hold is a final lock too (the deployment stopped short; its length says so).
   Both kinds: the exit segment becomes elastic of ``l0 = d / (1 + T_out / EA)`` (``T_out = T_b +
   lambda v^2``: its tension continuous), half its line joins the base, momentum conserved;
2. birth: the rule of :mod:`models.massive` (a bead on the exit chord when ``l0 > (1 + beta) l_seg``);
3. cut: after the final lock (never during a hold), where the base-to-capsule chord passes the centre
   of mass's local vertical (:func:`models.massive.swing_angle` changes sign); the flight
   (:mod:`ocp.problems.massive_flight`) finishes it by one RK4 step of the interpolated fraction of
   ``h`` from the step before.

Steps: a ``mapaccum`` of :data:`BLOCK` steps compiled to C (:mod:`ocp.jit`), built once per bead count,
law and atmosphere; ``h = H_OMEGA / omega_max`` (:func:`step_size`).  A law without a hold starts in
its last stage (``stage`` 2) and flies exactly as before the hold existed.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from models import massive, msis
from models.massive import P
from ocp.jit import compiled

BLOCK = 250
"""RK4 steps per compiled call."""

H_OMEGA = 2.5
"""Step times the fastest axial angular frequency (RK4: stable to 2.83 on the imaginary axis; at 1, 2
and 2.5 the 400 km relay flight's entry angle agrees to 3e-5 deg: RK4 damps the top axial modes)."""

ARM_M = 100.0
"""The passive stop is armed once the line is this much longer than where its stage began (r0, or the
hold's length), m: starting at rest (the paper's V_r = 0) the beads settle and the exit rate may dip
below zero, where a stop would lock at once."""

REEL_RESERVE = 0.1
"""The reel holds L plus this fraction (a choice; YES2 ran 5.7 % over 30 km); the line locks where it
runs out if it has not stopped (tether drag at 250 km keeps it going)."""

AUX = ("t", "k", "locked", "done", "t_lock", "theta_K", "peak_T", "th_a", "th_b", "l_lock", "th_prev",
       "v_lock", "snap_t", "dtheta_lock", "stage", "l_stage", "hold_end", "t_hold", "l_hold", "v_hold",
       "t_release")
"""The discrete state beside the physical one.  ``stage``: 0 before the hold, 1 in it, 2 the last
stage; ``l_stage`` the deployed length where the payout stage began (m); ``hold_end`` the time the hold
ends (s); ``t_hold``, ``l_hold``, ``v_hold`` the hold's start time, length and the payout rate the brake
stopped (s, m, m/s), ``t_release`` the time the reel was let go (s)."""

EXTRA = ("h", "t_lock_cmd", "cut_on", "hold_length", "hold_s")
"""The numbers after the plant's p and the law's q in the step's parameter vector (s, s, flag, m, s)."""


def step_size(p: np.ndarray, n: int) -> float:
    """h = H_OMEGA / (omega_max (1 + 3 zeta)), s: the bead chain's top axial mode ``2 c / l_seg``
    (c = sqrt(EA / lambda)), the short exit segment after a lock, or the massless line's spring on the
    reduced mass, with room for the damping's real eigenvalue (the top mode's rate: about 2.8 zeta omega)."""
    ea, lam, lseg, beta = p[P["EA"]], p[P["lambda"]], p[P["l_seg"]], p[P["beta"]]
    m2 = 1 / p[P["m_A"]] + 1 / p[P["M_s"]]
    omega = np.sqrt(ea / p[P["r0"]] * m2)  # the massless line, shortest at r0
    if lam > 0:
        omega = max(omega, np.sqrt(ea / (beta * lseg) * m2))
        c = np.sqrt(ea / lam)
        omega = max(omega, c / lseg * max(2.0, 1 / np.sqrt(beta * (0.5 + beta))))
    return float(min(1.0, H_OMEGA / (omega * (1 + 3 * p[P["zeta"]]))))


def layout(n: int, nq: int) -> tuple[int, int, int]:
    """(physical state size; step state size: physical, AUX, the snapshot before the cut; parameter size)."""
    nphys = 6 * (n + 2) + 1
    return nphys, nphys + len(AUX) + nphys, len(massive.PARAM_NAMES) + nq + len(EXTRA)


def rk4_step(f, x, t, h):
    """One classical RK4 step of ``dx/dt = f(x, t)`` over h s, on numbers or CasADi symbols: (x, t) after."""
    k1 = f(x, t)
    k2 = f(x + h / 2 * k1, t + h / 2)
    k3 = f(x + h / 2 * k2, t + h / 2)
    k4 = f(x + h * k3, t + h)
    return x + h / 6 * (k1 + 2 * k2 + 2 * k3 + k4), t + h


@lru_cache(maxsize=None)
def functions(n: int, law: ca.Function, atmosphere: tuple):
    """(ode, step, atmosphere label): ``ode(phys, t, k, locked, pa) -> phys_dot``; ``step(X, pa) -> X``."""
    rho_fn, label = msis.source(*atmosphere)
    nq = law.size1_in(3)
    nphys, nx, npa = layout(n, nq)
    npl = len(massive.PARAM_NAMES)
    phys, t, k, locked = ca.SX.sym("x", nphys), ca.SX.sym("t"), ca.SX.sym("k"), ca.SX.sym("locked")
    pa = ca.SX.sym("pa", npa)
    p, q = pa[:npl], pa[npl:npl + nq]
    h, t_lock_cmd, cut_on, hold_length, hold_s = (pa[npl + nq + i] for i in range(len(EXTRA)))

    def law_and_rate(x):
        _, _, _, rate = massive.segment_geometry(n, x)
        _, _, exit_seg, _ = massive.masks(n, k)
        v = ca.sum2(exit_seg * rate)
        return law(t, x[-1] + k * p[P["l_seg"]], v, q), v

    tension, _ = law_and_rate(phys)
    ode = ca.Function("massive_ode", [phys, t, k, locked, pa],
                      [massive.rhs(n, phys, k, locked, tension, p, rho_fn)])

    X = ca.SX.sym("X", nx)
    x0 = X[:nphys]
    aux = dict(zip(AUX, ca.vertsplit(X[nphys:nphys + len(AUX)])))
    done, lk, kk, tt, stage = aux["done"], aux["locked"], aux["k"], aux["t"], aux["stage"]
    he = h * (1 - done)

    x1, t1 = rk4_step(lambda x, tau: ode(x, tau, kk, lk, pa), x0, tt, he)
    geo = ca.Function("geo", [phys, k, t, pa], [*law_and_rate(phys), massive.segment_geometry(n, phys)[1],
                                                massive.masks(n, k)[2]])
    t_cmd, v1, length1, exit1 = geo(x1, kk, t1, pa)
    lseg = p[P["l_seg"]]
    out_m = x1[-1] + kk * lseg
    chord = ca.sum2(exit1 * length1)
    pos, vel = massive.unpack(n, x1)
    bodies = ca.DM(np.arange(n + 2)).T
    head_hot = ca.fabs(bodies - (n - kk + 1)) < 0.5
    x_head, v_head = ca.sum2(pos * ca.repmat(head_hot, 3, 1)), ca.sum2(vel * ca.repmat(head_hot, 3, 1))
    e_exit = (x_head - pos[:, 0]) / chord
    base_side = bodies < n - kk + 0.5  # the base and the stowed beads that ride with it

    def base_and_half_line(l0):
        """(the base's mass while paying out, half the exit line's mass), kg."""
        return p[P["M_s"]] - p[P["lambda"]] * (l0 + kk * lseg - p[P["r0"]]), p[P["lambda"]] * l0 / 2

    # 0. release: the hold's half of the exit line leaves the base (the reverse of the lock's kick)
    release = (1 - done) * (ca.fabs(stage - 1) < 0.5) * (t1 >= aux["hold_end"])
    m_base, dm = base_and_half_line(x1[-1])
    vel = vel - (release * dm / m_base * v1 * e_exit) @ base_side
    lk = lk - release
    # 1. lock: the hold (its length reached in the stage before it) or the final lock (the last stage)
    brake = t_cmd - (1 - p[P["exit_flux"]]) * p[P["lambda"]] * v1**2
    free = (1 - lk) * (1 - done)
    l_stage = ca.if_else(release, out_m, aux["l_stage"])
    hold_now = free * (stage < 0.5) * (out_m >= hold_length)
    final_now = free * (1 - hold_now) * ca.logic_or(ca.logic_or(t1 >= t_lock_cmd, ca.logic_and(
        v1 <= 0, out_m > l_stage + ARM_M)), out_m >= (1 + REEL_RESERVE) * (n + 1) * lseg)
    lock_now = hold_now + final_now
    t_out = ca.fmax(brake + p[P["lambda"]] * v1**2, 0)  # the line's tension just outside the deployer
    stretched = 1 + t_out / p[P["EA"]]
    x1[-1] = ca.if_else(lock_now, chord / stretched, x1[-1])
    lk1 = lk + lock_now
    # the lock stops the rod's line at the exit: half its mass joins the base, momentum conserved
    # (models.massive.body_masses)
    m_base, dm = base_and_half_line(x1[-1])
    vel = vel + (lock_now * dm / (m_base + dm) * v1 * e_exit) @ base_side
    stage1 = ca.if_else(hold_now, 1, ca.if_else(release + final_now > 0.5, 2, stage))
    # 2. birth
    born = (1 - lk1) * (1 - done) * p[P["birth"]] * (kk < n - 0.5) * (x1[-1] > (1 + p[P["beta"]]) * lseg)
    new_hot = ca.fabs(bodies - (n - kk)) < 0.5
    # a bead on the rod at l_seg stretched to the tension just outside the deployer, moving with the rod
    frac = ca.fmax(1 - lseg * stretched / chord, 0)
    x_new = pos[:, 0] + frac * (x_head - pos[:, 0])
    v_rel = v_head - vel[:, 0]
    v_new = vel[:, 0] + v1 * e_exit + frac * (v_rel - v1 * e_exit)
    sel = born * ca.repmat(new_hot, 3, 1)
    pos = pos + sel * (x_new @ ca.DM.ones(1, n + 2) - pos)
    vel = vel + sel * (v_new @ ca.DM.ones(1, n + 2) - vel)
    k1n = kk + born
    l0_born = ca.if_else(born, frac * chord / stretched, x1[-1])
    x1 = ca.vertcat(ca.reshape(pos, 3 * (n + 2), 1), ca.reshape(vel, 3 * (n + 2), 1), l0_born)
    # 3. cut (armed by the final lock only) and bookkeeping
    theta1 = massive.swing_angle(n, x1, k1n, lk1, p)
    cross = lk * (stage > 1.5) * (1 - done) * cut_on * (aux["th_prev"] * theta1 <= 0)
    seg_t, v_after = massive.tensions(n, x1, k1n, lk1, law(t1, x1[-1] + k1n * lseg, v1, q), p)
    _, _, exit_after, _ = massive.masks(n, k1n)
    line_t = seg_t + exit_after * (1 - lk1) * p[P["lambda"]] * v_after**2
    length_now = x1[-1] + k1n * lseg
    new_aux = {
        "t": t1, "k": k1n, "locked": lk1, "done": done + cross,
        "t_lock": ca.if_else(final_now, t1, aux["t_lock"]),
        "theta_K": ca.if_else(final_now, theta1, aux["theta_K"]),
        "peak_T": ca.if_else(done, aux["peak_T"], ca.fmax(aux["peak_T"], ca.mmax(line_t))),
        "th_a": ca.if_else(cross, aux["th_prev"], aux["th_a"]),
        "th_b": ca.if_else(cross, theta1, aux["th_b"]),
        "l_lock": ca.if_else(final_now, length_now, aux["l_lock"]),
        "th_prev": ca.if_else(done, aux["th_prev"], theta1),
        "v_lock": ca.if_else(final_now, v1, aux["v_lock"]),
        "snap_t": ca.if_else(cross, tt, aux["snap_t"]),
        "dtheta_lock": ca.if_else(final_now, (theta1 - aux["th_prev"]) / h, aux["dtheta_lock"]),
        "stage": stage1,
        "l_stage": l_stage,
        "hold_end": ca.if_else(hold_now, t1 + hold_s, aux["hold_end"]),
        "t_hold": ca.if_else(hold_now, t1, aux["t_hold"]),
        "l_hold": ca.if_else(hold_now, length_now, aux["l_hold"]),
        "v_hold": ca.if_else(hold_now, v1, aux["v_hold"]),
        "t_release": ca.if_else(release, t1, aux["t_release"]),
    }
    snap = ca.if_else(cross, x0, X[nphys + len(AUX):])
    x_keep = ca.if_else(done, x0, x1)
    out = ca.vertcat(x_keep, *[new_aux[a] for a in AUX], snap)
    step = ca.Function("massive_step", [X, pa], [out])
    return ode, step, label


@lru_cache(maxsize=None)
def block(n: int, law: ca.Function, atmosphere: tuple, batch: int = 1, threads: int = 1):
    """(the compiled block of :data:`BLOCK` steps, mapped over ``batch`` columns; its compile time, s;
    whether it is native code)."""
    _, step, _ = functions(n, law, atmosphere)
    X, pa = ca.MX.sym("X", step.size1_in(0)), ca.MX.sym("pa", step.size1_in(1))
    chain = step.mapaccum("massive_chain", BLOCK)
    fn = ca.Function(f"massive_block_{n}_{law.name()}", [X, pa], [chain(X, pa)[:, -1]])
    comp = compiled(fn)
    out = comp.function
    if batch > 1:  # the compiled block, mapped on threads (generated C would run a map serially)
        out = out.map(batch, "thread", threads)
    return out, comp.compile_time_s, comp.native
