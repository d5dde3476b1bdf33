"""The compiled step of the massive tether plant (:mod:`models.massive`): leapfrog, then the discrete maps.

One step: a drift-kick-drift leapfrog (Stormer-Verlet) of the plant's SX right-hand side over a fixed
step (:func:`leapfrog_step`: one evaluation of the forces a step, where RK4 takes four), then, in this
order:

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
2. birth: the rule of :mod:`models.massive` (a bead on the exit chord when ``l0 > (1 + beta) l_seg``).

After the final lock a column stands still (its step is 0) until the block ends; the flight
(:mod:`ocp.problems.massive_flight`) then takes theta_K and the swing rate at the lock from that state
and flies the locked swing in the block of :mod:`ocp.problems.massive_locked`, which makes the cut
(where the base-to-capsule chord passes the centre of mass's local vertical).

Two step sizes (:func:`step_size`, :data:`H_MARGIN` of the leapfrog's stability limit over the fastest
axial mode): paying out, ``h`` of the bead chain alone (the exit segment is the brake's rod, no spring);
locked (a hold here, the final lock's swing in the locked block), ``h_locked`` with the exit segment a
spring, here at its shortest (:func:`locked_worst_step`), 0.69 of ``h`` at beta = 0.25.

The slow forces (J2 and drag, :data:`SLOW`) are split off (Strang): every :data:`SLOW_STEPS` steps they
kick the velocities once, in the middle of their interval, by their acceleration at that instant times
the interval (from where the last kick's interval ended to as far past the kick as before it, so the
intervals tile the time where the step changes), between two halves of steps under the rest of the
forces; the cut's partial step brings their impulse to the cut's time.  The split's error is second
order in the interval (1.8 s at 20 beads; see :data:`SLOW_STEPS`); the density (a degree-24 Chebyshev
series at 23 points) and the drag were 40 % of a step's operations.

Steps: a ``mapaccum`` of :data:`BLOCK` steps compiled to C (:mod:`ocp.jit`), built once per bead count,
law and atmosphere.  A law without a hold starts in its last stage (``stage`` 2) and flies exactly as
before the hold existed.
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from models import massive, msis
from models.massive import P
from ocp.jit import compiled

BLOCK = 250
"""Leapfrog steps per compiled call."""

H_MARGIN = 0.9
"""Step times the fastest axial angular frequency, as a fraction of the leapfrog's stability limit on
that mode (:func:`stability_limit`; :func:`step_size`)."""

H_OMEGA_UNDAMPED = 0.9
"""The step times the fastest axial angular frequency of an undamped line (zeta = 0), rising linearly to
:data:`H_MARGIN` of the stability limit at zeta = :data:`ZETA_FULL`.  The leapfrog has no numerical
damping: a line that goes slack (the bilinear spring of a segment) gains energy at its slack-taut
crossings above about ``h w = 1`` (a 5 km undamped line on 5 beads, 3000 s: relative energy drift 1e-12
at 1.0, 3e-10 at 1.4, 4e-9 at 1.8, where the line buckles);
with zeta = 0.05 at ``h w = 1.44`` it drifts by 2e-14 of the orbit's energy and stays straight."""

ZETA_FULL = 0.05
"""The damping ratio from which the step is :data:`H_MARGIN` of the stability limit."""

SLOW = ("J2", "CdA_capsule", "CdA_base", "Cd_d_tether")
"""The slow forces, J2 and every drag (with the atmosphere): an operator split, Strang's, their kick of
:data:`SLOW_STEPS` steps between two halves of that many steps of the rest (:func:`_compiled_block`)."""

SLOW_STEPS = 50
"""Steps per slow kick (even, a divisor of :data:`BLOCK`).  The split's check, for a step resonance of
the kicks with the line's axial modes (0.6 to 44 rad/s at 20 beads) as well: the 400 km relay flight on
the dispersion's plant (20 beads, every drag and J2) gives the entry angle -1.4317435, -1.4317436,
-1.4317425 and -1.4317450 deg and the peak tension 11.685, 11.685, 11.685 and 11.695 N at 2, 10, 50 and
250 steps a kick (intervals 0.07, 0.36, 1.79 and 8.96 s)."""

LAW_SAMPLES = 8
"""Points of a step where the tension law is averaged for the step's brake force (:func:`functions`):
a relay's switch inside a step then weighs each tension by its time, to h / 16 (sampled at the half step
alone, the switch time's error of up to h / 2 moved the massless limit's entry angle 1.5e-4 deg at
Table 1's 5th case)."""

ARM_M = 100.0
"""The passive stop is armed once the line is this much longer than where its stage began (r0, or the
hold's length), m: starting at rest (the paper's V_r = 0) the beads settle and the exit rate may dip
below zero, where a stop would lock at once."""

REEL_RESERVE = 0.1
"""The reel holds L plus this fraction (a choice; YES2 ran 5.7 % over 30 km); the line locks where it
runs out if it has not stopped (tether drag at 250 km keeps it going)."""

AUX = ("t", "k", "locked", "done", "t_lock", "theta_K", "peak_T", "th_a", "th_b", "l_lock", "th_prev",
       "v_lock", "dtheta_lock", "stage", "l_stage", "hold_end", "t_hold", "l_hold", "v_hold",
       "t_release", "t_slow")
"""The discrete state beside the physical one.  ``peak_T``: the largest line tension where the forces are
evaluated (the half steps; :func:`models.massive.rhs`), N.  ``stage``: 0 before the hold, 1 in it, 2 the last
stage; ``l_stage`` the deployed length where the payout stage began (m); ``hold_end`` the time the hold
ends (s); ``t_hold``, ``l_hold``, ``v_hold`` the hold's start time, length and the payout rate the brake
stopped (s, m, m/s), ``t_release`` the time the reel was let go (s); ``t_slow`` the time to which the
slow forces' impulse has been given (s, :data:`SLOW_STEPS`)."""

EXTRA = ("h", "h_locked", "t_lock_cmd", "cut_on", "hold_length", "hold_s", "reel")
"""The numbers after the plant's p and the law's q in the step's parameter vector: the step paying out
and locked (s, s, :func:`step_size`), the lock time (s), the cut's flag, the hold's length (m) and
duration (s), the reel's length (m; ``(1 + REEL_RESERVE) (N + 1) l_seg`` of the plant's N beads, also
where a step of fewer beads flies its first part, :func:`ocp.problems.massive_flight.levels`)."""

H_MAX = 1.0
"""The longest step, s."""


@lru_cache(maxsize=None)
def stability_limit(z: float) -> float:
    """The largest ``h w`` at which :func:`leapfrog_step` (the damping force at the predicted half-step
    velocity) is stable on the damped oscillator ``x'' = -w^2 x - 2 z w x'``: where the spectral radius of
    its 3 x 3 step map on (x, x', the last acceleration) first exceeds 1 (bisection to 1e-6).  2.0 at
    z = 0; 1.737, 1.172, 0.636 and 0.343 at z = 0.071, 0.28, 0.71 and 1.41."""

    def radius(hw):
        cols = []
        for x, u, a_prev in np.eye(3):
            x_m, u_p = x + hw / 2 * u, u + hw / 2 * a_prev
            a = -x_m - 2 * z * u_p
            u1 = u + hw * a
            cols.append((x_m + hw / 2 * u1, u1, a))
        return np.max(np.abs(np.linalg.eigvals(np.array(cols).T)))

    lo, hi = 1e-3, 0.01
    while radius(hi) <= 1 + 1e-12:
        lo, hi = hi, hi + 0.01
    while hi - lo > 1e-6:
        mid = 0.5 * (lo + hi)
        lo, hi = (mid, hi) if radius(mid) <= 1 + 1e-12 else (lo, mid)
    return lo


def step_size(p: np.ndarray, n: int, exit_m: float | None = None) -> float:
    """h = H_MARGIN stability_limit(sqrt(2) zeta) / omega_max, s: the chain's top (zigzag) mode has the
    damping ratio ``sqrt(2) zeta`` (less below zeta = ZETA_FULL: :data:`H_OMEGA_UNDAMPED`).  At zeta =
    0.05, ``h omega_max = 1.563`` (the factor ``1.8 / (1 + 5 zeta)`` before it gave 1.44, 0.83 of the limit).

    ``exit_m``: the unstretched length of an elastic exit segment (locked: a hold or the final lock), m;
    None while paying out, when the exit segment is the brake's rod and no spring.  omega_max: paying out,
    the bead chain's top axial mode ``2 c / l_seg`` (c = sqrt(EA / lambda)); locked, also that of the chain
    with the exit segment of ``b l_seg`` (``b = exit_m / l_seg``), ``(c / l_seg) sqrt(max(4, 2 / b + 1.3 b))``
    (the largest eigenvalue of its stiffness over mass, bounded from above within 1 % for b in [0.05, 1.25];
    at b = beta, the shortest, the old 1 / (beta (0.5 + beta)) was 20 % low at beta = 0.25), and the
    exit spring on the reduced mass of capsule and base, ``sqrt(EA / exit_m (1 / m_A + 1 / M_s))``.  A
    massless line (no beads, no chain) has only that spring, and takes its bound at r0 (the shortest line)
    in both phases: it keeps the law's sampling of a relay switch as fine as before, and the locked step
    never longer than the pay-out one (``step_s`` bounds every step of a flight)."""
    ea, lam, lseg = p[P["EA"]], p[P["lambda"]], p[P["l_seg"]]
    m2 = 1 / p[P["m_A"]] + 1 / p[P["M_s"]]
    if lam > 0:
        c = np.sqrt(ea / lam)
        omega = 2 * c / lseg
        if exit_m is not None:
            b = exit_m / lseg
            omega = max(omega, np.sqrt(ea / exit_m * m2), c / lseg * np.sqrt(max(4.0, 2 / b + 1.3 * b)))
    else:
        omega = np.sqrt(ea / p[P["r0"]] * m2)
    zeta = p[P["zeta"]]
    full = H_MARGIN * stability_limit(round(float(np.sqrt(2) * max(zeta, ZETA_FULL)), 12))
    factor = full if zeta >= ZETA_FULL else H_OMEGA_UNDAMPED + (full - H_OMEGA_UNDAMPED) * zeta / ZETA_FULL
    return float(min(H_MAX, factor / omega))


def locked_worst_step(p: np.ndarray, n: int) -> float:
    """The step of a locked line whose exit segment is at its shortest (beta l_seg), s: the step while a
    hold or the final lock may lock the exit segment inside a block."""
    return step_size(p, n, p[P["beta"]] * p[P["l_seg"]])


def layout(n: int, nq: int) -> tuple[int, int, int]:
    """(physical state size; step state size: physical, AUX, the last rate (:func:`leapfrog_step`);
    parameter size)."""
    nphys = 6 * (n + 2) + 1
    return nphys, nphys + len(AUX) + 3 * (n + 2) + 1, len(massive.PARAM_NAMES) + nq + len(EXTRA)


def leapfrog_step(f, x, rate, t, h):
    """One drift-kick-drift leapfrog step over h s of ``x = (q, u, l0)`` (positions, velocities, the exit
    length) with ``q' = u`` and ``(u', l0') = f(x, t)[0]``, on CasADi symbols: (x, f's outputs at the half
    step, t) after.

        q_m = q + h/2 u,   u_p = u + h/2 a_prev,   l_m = l0 + h/2 l0'_prev,
        (a, l0') = f((q_m, u_p, l_m), t + h/2),
        u+ = u + h a,   q+ = q_m + h/2 u+,   l0+ = l0 + h l0'.

    Second order; symplectic (and exactly conserving angular momentum) for forces of position alone.
    The velocity-dependent forces (segment damping, drag, the deployer's recoil) and the exit length,
    whose rate is the payout speed, are taken at the half step predicted from the last step's rate
    ``(a_prev, l0'_prev)``, an O(h^2) error: the step stays second order with one evaluation of f.
    The discrete maps between steps make ``a_prev`` of a bead just born or locked stale for one step
    (an O(h^2) error once per event)."""
    nb = (x.shape[0] - 1) // 2
    q, u, l0 = x[:nb], x[nb:2 * nb], x[-1]
    out = f(ca.vertcat(q + h / 2 * u, u + h / 2 * rate[:nb], l0 + h / 2 * rate[-1]), t + h / 2)
    u1 = u + h * out[0][:nb]
    return ca.vertcat(q + h / 2 * (u + u1), u1, l0 + h * out[0][-1]), out, t + h


@lru_cache(maxsize=None)
def functions(n: int, law: ca.Function, atmosphere: tuple):
    """(ode, step, kick, cut, atmosphere label): ``ode(phys, t, k, locked, pa) -> phys_dot`` (the whole
    plant); ``step(X, pa) -> X`` (the fast forces: every force but J2 and drag; a column past its final
    lock stands still); ``kick(X, pa, frozen) -> X`` (J2 and drag over :data:`SLOW_STEPS` steps, none
    where ``frozen`` is 1); ``cut(phys, rate, t, k, pa, h, t_slow) -> phys``: one locked leapfrog step of
    h s (the cut's partial step, h < 0 back from the step after the crossing) with the slow forces'
    impulse brought to its end."""
    rho_fn, label = msis.source(*atmosphere)
    nq = law.size1_in(3)
    nphys, nx, npa = layout(n, nq)
    npl = len(massive.PARAM_NAMES)
    phys, t, k, locked = ca.SX.sym("x", nphys), ca.SX.sym("t"), ca.SX.sym("k"), ca.SX.sym("locked")
    pa = ca.SX.sym("pa", npa)
    p, q = pa[:npl], pa[npl:npl + nq]
    h, h_locked, t_lock_cmd, cut_on, hold_length, hold_s, reel = (pa[npl + nq + i] for i in range(len(EXTRA)))

    def brake(x, tau, kk, span, length_rate):
        """The law at x (time tau) averaged over :data:`LAW_SAMPLES` points of ``span`` s centred on tau
        (its deployed length moving at ``length_rate``); with no span the law itself."""
        _, _, _, rate = massive.segment_geometry(n, x)
        v, length = ca.sum2(massive.masks(n, kk)[2] * rate), x[-1] + kk * p[P["l_seg"]]
        if span is None:
            return law(tau, length, v, q)
        offsets = (np.arange(LAW_SAMPLES) + 0.5) / LAW_SAMPLES - 0.5
        return sum(law(tau + o * span, length + o * span * length_rate, v, q) for o in offsets) / LAW_SAMPLES

    tension = ca.SX.sym("T")
    p_fast = ca.vertcat(*[0 if name in SLOW else p[i] for i, name in enumerate(massive.PARAM_NAMES)])
    xdot, line_tension = massive.rhs(n, phys, k, locked, tension, p_fast, lambda alt: 0 * alt,
                                     line_tension=True)
    law_now = brake(phys, t, k, None, 0.0)
    full = ca.substitute(massive.rhs(n, phys, k, locked, tension, p, rho_fn), tension, law_now)
    nb = 3 * (n + 2)
    nrate = nb + 1
    forces = ca.Function("massive_forces", [phys, t, k, locked, pa, tension], [xdot[nb:], line_tension])
    ode = ca.Function("massive_ode", [phys, t, k, locked, pa], [full])
    slow = ca.Function("massive_slow", [phys, t, k, locked, pa],
                       [full[nb:2 * nb] - ca.substitute(xdot[nb:2 * nb], tension, law_now)], {"cse": True})
    rate, hs, t_slow = ca.SX.sym("rate", nrate), ca.SX.sym("h"), ca.SX.sym("t_slow")
    x_cut = leapfrog_step(lambda x, tau: forces(x, tau, k, 1.0, pa, 0.0), phys, rate, t, hs)[0]
    x_cut[nb:2 * nb] += (t + hs - t_slow) * slow(x_cut, t + hs, k, 1.0, pa)
    cut = ca.Function("massive_cut", [phys, rate, t, k, pa, hs, t_slow], [x_cut])

    X = ca.SX.sym("X", nx)
    x0 = X[:nphys]
    at = nphys + len(AUX)
    aux = dict(zip(AUX, ca.vertsplit(X[nphys:at])))
    rate0 = X[at:at + nrate]
    lk, kk, tt, stage = aux["locked"], aux["k"], aux["t"], aux["stage"]
    # a hold: the exit segment a spring; after the final lock the column waits for the locked block
    final = lk * (stage > 1.5)
    he = ca.if_else(lk, h_locked, h) * (1 - final)

    x1, (rate1, half_tension), t1 = leapfrog_step(
        lambda x, tau: forces(x, tau, kk, lk, pa, brake(x, tau, kk, he, rate0[-1])), x0, rate0, tt, he)
    lseg = p[P["l_seg"]]
    out_m = x1[-1] + kk * lseg
    pos, vel = massive.unpack(n, x1)
    bodies = ca.DM(np.arange(n + 2)).T
    head_hot = ca.fabs(bodies - (n - kk + 1)) < 0.5
    x_head, v_head = ca.sum2(pos * ca.repmat(head_hot, 3, 1)), ca.sum2(vel * ca.repmat(head_hot, 3, 1))
    chord = ca.sqrt(ca.sumsqr(x_head - pos[:, 0]) + 1e-12)  # the exit segment's (massive.segment_geometry)
    e_exit = (x_head - pos[:, 0]) / chord
    v1 = ca.dot(e_exit, v_head - vel[:, 0])
    t_cmd = law(t1, out_m, v1, q)
    base_side = bodies < n - kk + 0.5  # the base and the stowed beads that ride with it

    def base_and_half_line(l0):
        """(the base's mass while paying out, half the exit line's mass), kg."""
        return p[P["M_s"]] - p[P["lambda"]] * (l0 + kk * lseg - p[P["r0"]]), p[P["lambda"]] * l0 / 2

    # 0. release: the hold's half of the exit line leaves the base (the reverse of the lock's kick)
    release = (ca.fabs(stage - 1) < 0.5) * (t1 >= aux["hold_end"])
    m_base, dm = base_and_half_line(x1[-1])
    base_dv = -release * dm / m_base  # times v1 e_exit, on the base side (below, with the lock's)
    lk = lk - release
    # 1. lock: the hold (its length reached in the stage before it) or the final lock (the last stage)
    brake = t_cmd - (1 - p[P["exit_flux"]]) * p[P["lambda"]] * v1**2
    free = 1 - lk
    l_stage = ca.if_else(release, out_m, aux["l_stage"])
    hold_now = free * (stage < 0.5) * (out_m >= hold_length)
    final_now = free * (1 - hold_now) * ca.logic_or(ca.logic_or(t1 >= t_lock_cmd, ca.logic_and(
        v1 <= 0, out_m > l_stage + ARM_M)), out_m >= reel)
    lock_now = hold_now + final_now
    t_out = ca.fmax(brake + p[P["lambda"]] * v1**2, 0)  # the line's tension just outside the deployer
    stretched = 1 + t_out / p[P["EA"]]
    x1[-1] = ca.if_else(lock_now, chord / stretched, x1[-1])
    lk1 = lk + lock_now
    # the lock stops the rod's line at the exit: half its mass joins the base, momentum conserved
    # (models.massive.body_masses)
    m_base, dm = base_and_half_line(x1[-1])
    vel = vel + ((base_dv + lock_now * dm / (m_base + dm)) * v1 * e_exit) @ base_side
    stage1 = ca.if_else(hold_now, 1, ca.if_else(release + final_now > 0.5, 2, stage))
    # 2. birth
    born = (1 - lk1) * p[P["birth"]] * (kk < n - 0.5) * (x1[-1] > (1 + p[P["beta"]]) * lseg)
    new_hot = ca.fabs(bodies - (n - kk)) < 0.5
    # a bead on the rod at l_seg stretched to the tension just outside the deployer, moving with the rod
    frac = ca.fmax(1 - lseg * stretched / chord, 0)
    x_new = pos[:, 0] + frac * (x_head - pos[:, 0])
    v_rel = v_head - vel[:, 0]
    v_new = vel[:, 0] + v1 * e_exit + frac * (v_rel - v1 * e_exit)
    # (the new bead was stowed: where the base is, at its velocity)
    pos = pos + (born * (x_new - pos[:, 0])) @ new_hot
    vel = vel + (born * (v_new - vel[:, 0])) @ new_hot
    k1n = kk + born
    l0_born = ca.if_else(born, frac * chord / stretched, x1[-1])
    x1 = ca.vertcat(ca.reshape(pos, 3 * (n + 2), 1), ca.reshape(vel, 3 * (n + 2), 1), l0_born)
    # bookkeeping (the cut, theta_K and the swing rate at the lock: ocp.problems.massive_locked)
    length_now = x1[-1] + k1n * lseg
    new_aux = {
        **aux, "t": t1, "k": k1n, "locked": lk1,
        "t_lock": ca.if_else(final_now, t1, aux["t_lock"]),
        "peak_T": ca.fmax(aux["peak_T"], half_tension),
        "l_lock": ca.if_else(final_now, length_now, aux["l_lock"]),
        "v_lock": ca.if_else(final_now, v1, aux["v_lock"]),
        "stage": stage1,
        "l_stage": l_stage,
        "hold_end": ca.if_else(hold_now, t1 + hold_s, aux["hold_end"]),
        "t_hold": ca.if_else(hold_now, t1, aux["t_hold"]),
        "l_hold": ca.if_else(hold_now, length_now, aux["l_hold"]),
        "v_hold": ca.if_else(hold_now, v1, aux["v_hold"]),
        "t_release": ca.if_else(release, t1, aux["t_release"]),
    }
    out = ca.vertcat(x1, *[new_aux[a] for a in AUX], rate1[:nb], (1 - lk1) * rate1[-1])
    step = ca.Function("massive_step", [X, pa], [out], {"cse": True})
    # the slow forces' kick, in the middle of its SLOW_STEPS steps (none in a frozen column: after the
    # final lock in this block, after the cut in the locked one): the impulse from t_slow (where the last
    # kick's interval ended) to as far past the kick as before it
    frozen = ca.SX.sym("frozen")
    ds = 2 * (tt - aux["t_slow"]) * (1 - frozen)
    kicked = ca.vertcat(X[:nb], X[nb:2 * nb] + ds * slow(x0, tt, kk, lk, pa), X[2 * nb:])
    kicked[nphys + AUX.index("t_slow")] += ds
    kick = ca.Function("massive_kick", [X, pa, frozen], [kicked])
    return ode, step, kick, cut, label


@lru_cache(maxsize=None)
def _compiled_block(n: int, law: ca.Function, atmosphere: tuple):
    """The compiled block of :data:`BLOCK` steps on one column (:mod:`ocp.jit`): BLOCK / SLOW_STEPS times
    SLOW_STEPS / 2 steps, the slow kick, SLOW_STEPS / 2 steps (Strang's splitting)."""
    _, step, kick, _, _ = functions(n, law, atmosphere)
    X, pa = ca.MX.sym("X", step.size1_in(0)), ca.MX.sym("pa", step.size1_in(1))
    half = step.mapaccum("massive_half", SLOW_STEPS // 2)
    mid, nphys = half(X, pa)[:, -1], layout(n, law.size1_in(3))[0]
    final = mid[nphys + AUX.index("locked")] * (mid[nphys + AUX.index("stage")] > 1.5)  # frozen
    split = ca.Function("massive_split", [X, pa], [half(kick(mid, pa, final), pa)[:, -1]])
    chain = split.mapaccum("massive_chain", BLOCK // SLOW_STEPS)
    fn = ca.Function(f"massive_block_{n}_{law.name()}", [X, pa], [chain(X, pa)[:, -1]])
    return compiled(fn)


@lru_cache(maxsize=None)
def block(n: int, law: ca.Function, atmosphere: tuple, batch: int = 1, threads: int = 1):
    """(the compiled block of :data:`BLOCK` steps, mapped over ``batch`` columns; its compile time, s;
    whether it is native code)."""
    comp = _compiled_block(n, law, atmosphere)
    out = comp.function
    if batch > 1:  # the compiled block, mapped on threads (generated C would run a map serially)
        out = out.map(batch, "thread", min(threads, batch))
    return out, comp.compile_time_s, comp.native
