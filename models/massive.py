"""A massive tether: lumped masses in an Earth-centred inertial frame, full 3D.

Frame and bodies.  Earth-centred inertial (ECI), z along Earth's pole (the axis of J2 and of
the atmosphere's rotation), SI throughout.  The chain is ``b_0 = base, b_1 ... b_N = beads,
b_{N+1} = capsule``; segment ``i`` joins ``b_i`` and ``b_{i+1}``.  State
``x = (P (3 x B), V (3 x B), l0)`` with ``B = N + 2`` (positions and velocities, column per
body) and ``l0`` the unstretched length of the exit segment (the line between the deployer and
the nearest bead); the discrete state ``(k, locked)`` (active beads, lock flag) is carried
beside it by the flight (:mod:`ocp.problems.massive_flight`).

Bead birth (fixed state size).  All N beads are pre-allocated "stowed" at the base: they ride
with it (acceleration = the base's) and have no mass.  Beads become active in the order
``N, N-1, ..., 1`` (the first one born is next to the capsule), so with ``k`` active beads
segments ``i > N - k`` are fixed-length elastic segments of unstretched length ``l_seg``, segment
``N - k`` is the exit segment (its inner end ``b_{N-k}`` rides with the base), and segments
``i < N - k`` are stowed.  Rule: while paying out, when ``l0 > (1 + beta) l_seg`` a bead is born
on the exit segment's chord at ``l_seg (1 + T_out / EA)`` from the head (the new segment born
stretched to the tension just outside the deployer, ``T_out = T_b + lambda v^2``, so no tension
jumps), moving with the rod (out at the payout rate ``v`` along the chord, across it at the
chord-interpolated velocity: the rod's momentum is conserved), and ``l0`` the rest of the chord
unstretched by ``T_out``.  So every line element outside the exit segment has the fixed length
``l_seg`` it was born with (a segment's mass and stiffness never change), and the exit segment
stays between ``beta l_seg`` and ``(1 + beta) l_seg`` long, never of zero length: the "fixed
maximum segment length" rule of deployment simulators, with ``l_seg = L / (N + 1)`` so that the
last bead is born just before the design length L.  With no line mass (``lambda = 0``) no bead is
born: base and capsule on a massless line, the exact two-body model.

Masses (lumped).  Each elastic segment puts half its mass ``lambda l_seg`` on each end.  While
paying out, the exit segment's line (mass ``lambda l0``) is a straight rod from the deployer whose
material slides out at the payout rate: it moves axially with its head (the newest bead, or the
capsule while ``k = 0``) and laterally as the chord turns, so the head carries an axial mass
``m_h + lambda l0`` and a lateral one ``m_h + lambda l0 / 2``, with the rod's gravity taken at its
midpoint (:func:`_paying_head`; lumping the rod on its head doubled its gravity gradient, a
second-order error in ``l_seg`` that moved the entry angle 0.03 deg from 10 to 20 beads).  At the lock
the rod becomes an elastic segment: half its mass joins the base, momentum conserved.  The capsule is
``m_A`` plus its half segment; the base is ``M_s - lambda (l - r0)`` (the spool gives up what it pays
out; ``l = l0 + k l_seg``).

Forces.
* Gravity on every body: ``-mu r / |r|^3`` and, optionally, J2
  ``a_J2 = -(3/2) J2 mu R_e^2 / |r|^5 (x (1 - 5 z^2/r^2), y (1 - 5 z^2/r^2), z (3 - 5 z^2/r^2))``.
* Elastic segments (Kelvin-Voigt): ``T = max(0, EA (d - l_u) / l_u + c d')`` while ``d > l_u``
  (``d`` the chord length), ``T = 0`` when slack (no compression); ``c = 2 zeta sqrt(k mu_r)``,
  ``k = EA / l_u``, ``mu_r`` the reduced mass of the two ends: ``zeta`` is each segment's damping
  ratio (scenario keys ``tether_axial_stiffness_N``, ``tether_damping_ratio``).
* The deployer.  While paying out at ``v = e . (v_head - v_base)`` (``e`` the exit chord's unit
  vector) the head gains mass at ``lambda v`` from a spool at rest on the base:
  ``m_h dv_h/dt = F_h - lambda v (v_h - v_base)`` (momentum is conserved: the base loses that mass
  at its own velocity).  That recoil is the momentum flux ``lambda v^2`` along the line.  The brake
  acts on the line inside the deployer with force ``T_b``; two readings of the law T:
  - ``exit_flux = True`` (default): the law is the brake force, ``T_b = T``; the tension just
    outside the deployer is ``T + lambda v^2``.  A flown passive deployer: the line unwinds off a
    stationary spool through a friction (barberpole) brake, and SEDS's ground tests found its
    tension "had a fixed component and a velocity-squared component, with the V^2 term dominant"
    above about 5 m/s (J. A. Carroll, SEDS Deployer Design and Flight Performance, AIAA 93-4764,
    1993).  That measured v^2 term is not shown there to equal lambda v^2.
  - ``exit_flux = False``: the law is the exit tension, ``T_b = T - lambda v^2``; the deployer
    itself supplies the flux (a driven reel; ``T_b < 0`` where ``lambda v^2 > T`` is a motor).
  When locked the exit segment is elastic of the length it had (its tension continuous).
* Drag on each elastic and exit segment: ``-1/2 rho Cd_t d_t |v_n| v_n l`` with ``v_n`` the
  component of the midpoint's air-relative velocity normal to the chord (cylinder, ``Cd_t`` stated
  in :class:`PlantOptions`), half to each end; on the capsule (sphere) and the base
  ``-1/2 rho Cd A |v_r| v_r``.  The air co-rotates with Earth: ``v_r = v - omega_E z x r``.
  ``rho(h)``, ``h = |r| - R_e``, from :mod:`models.msis` (NRLMSIS 2.0) or the package's table.

:func:`rhs` builds ``xdot = f(x, k, locked, T, p)`` as SX; :func:`parameters` the vector ``p``.
"""

from __future__ import annotations

from dataclasses import dataclass, fields

import casadi as ca
import numpy as np

J2_EARTH = 1.08263e-3
"""Earth's J2 (WGS-84 / EGM96 value)."""

PARAM_NAMES = ("mu", "R_e", "J2", "lambda", "l_seg", "EA", "zeta", "m_A", "M_s", "CdA_capsule",
               "CdA_base", "Cd_d_tether", "omega_E", "exit_flux", "beta", "r0", "birth")
"""Plant parameter vector p (SI; flags 0/1)."""
P = {name: i for i, name in enumerate(PARAM_NAMES)}


def _check(key, value, lo, hi, lo_open=False):
    ok = np.isfinite(value) and (value > lo if lo_open else value >= lo) and value <= hi
    if not ok:
        raise ValueError(f"plant option {key!r} = {value} is outside its valid range "
                         f"{'(' if lo_open else '['}{lo}, {hi}]")


@dataclass(frozen=True)
class PlantOptions:
    """The massive plant's physics switches and line/body data (SI; names carry units).

    The line's mass per length is ``tether_linear_density_kg_m`` if given, else
    ``tether_material_density_kg_m3 * pi d^2 / 4`` with ``d = tether_diameter_m`` (0.5 mm Dyneema,
    970 kg/m^3: 0.19 g/m, the issue's paper scale), else 0 (a massless line).  Drag coefficients:
    a thin cylinder in free-molecular flow, Cd = 2.2 on its projected area d l; a sphere, 2.0
    (free-molecular, diffuse); the base, 2.2 on ``base_area_m2``.
    """

    n_beads: int = 20
    tether_linear_density_kg_m: float | None = None
    tether_material_density_kg_m3: float | None = None
    tether_diameter_m: float = 0.5e-3
    tether_cd: float = 2.2
    capsule_diameter_m: float = 0.4
    capsule_cd: float = 2.0
    base_area_m2: float = 10.0
    base_cd: float = 2.2
    tether_drag: bool = False
    capsule_drag: bool = False
    base_drag: bool = False
    j2: bool = False
    inclination_deg: float = 63.0
    out_of_plane_deg: float = 0.0
    in_plane_deg: float = 0.0
    exit_flux: bool = True
    atmosphere: str = "msis"
    f107: float = 150.0
    ap: float = 15.0
    axial_stiffness_N: float | None = 2e5
    birth_beta: float = 0.25

    def __post_init__(self) -> None:
        if isinstance(self.n_beads, bool) or not isinstance(self.n_beads, (int, np.integer)) \
                or not 1 <= self.n_beads <= 400:
            raise ValueError(f"plant option 'n_beads' = {self.n_beads!r} must be an integer in [1, 400]")
        if self.tether_linear_density_kg_m is not None:
            _check("tether_linear_density_kg_m", self.tether_linear_density_kg_m, 0.0, 1.0)
        if self.tether_material_density_kg_m3 is not None:
            _check("tether_material_density_kg_m3", self.tether_material_density_kg_m3, 0.0, 2e4)
            if not self.tether_diameter_m > 0:
                raise ValueError(f"plant option 'tether_diameter_m' = {self.tether_diameter_m} must be "
                                 "> 0 when 'tether_material_density_kg_m3' is set "
                                 "(the line's mass is rho pi d^2/4)")
        _check("tether_diameter_m", self.tether_diameter_m, 0.0, 0.1)
        for key in ("tether_cd", "capsule_cd", "base_cd"):
            _check(key, getattr(self, key), 0.0, 10.0)
        _check("capsule_diameter_m", self.capsule_diameter_m, 0.0, 10.0)
        _check("base_area_m2", self.base_area_m2, 0.0, 1e3)
        _check("inclination_deg", self.inclination_deg, 0.0, 180.0)
        _check("out_of_plane_deg", self.out_of_plane_deg, -45.0, 45.0)
        _check("in_plane_deg", self.in_plane_deg, -80.0, 80.0)
        _check("f107", self.f107, 60.0, 350.0)
        _check("ap", self.ap, 0.0, 400.0)
        _check("birth_beta", self.birth_beta, 0.05, 1.0)
        if self.axial_stiffness_N is not None:
            _check("axial_stiffness_N", self.axial_stiffness_N, 0.0, 1e10, lo_open=True)
        if self.atmosphere not in ("msis", "table"):
            raise ValueError(f"plant option 'atmosphere' must be 'msis' or 'table', got {self.atmosphere!r}")

    @property
    def line_density(self) -> float:
        """lambda, kg/m."""
        if self.tether_linear_density_kg_m is not None:
            return float(self.tether_linear_density_kg_m)
        if self.tether_material_density_kg_m3 is not None:
            return float(self.tether_material_density_kg_m3 * np.pi * self.tether_diameter_m**2 / 4)
        return 0.0

    def replace(self, **changes) -> "PlantOptions":
        """A validated copy with some options changed (unknown names refused)."""
        names = {f.name for f in fields(self)}
        unknown = sorted(set(changes) - names)
        if unknown:
            raise ValueError(f"unknown plant option(s) {', '.join(unknown)}; "
                             f"valid: {', '.join(sorted(names))}")
        return type(self)(**{**{f.name: getattr(self, f.name) for f in fields(self)}, **changes})


def parameters(scenario, options: PlantOptions, length_m: float, omega_earth: float) -> np.ndarray:
    """p of :data:`PARAM_NAMES` for one case (``length_m`` sets ``l_seg = L / (N + 1)``)."""
    lam = options.line_density
    ea = options.axial_stiffness_N or scenario.tether_axial_stiffness_N
    if not ea > 0:
        raise ValueError("scenario key 'tether_axial_stiffness_N' must be > 0 for the massive plant")
    cda_c = options.capsule_cd * np.pi * options.capsule_diameter_m**2 / 4 if options.capsule_drag else 0.0
    cda_b = options.base_cd * options.base_area_m2 if options.base_drag else 0.0
    cdd = options.tether_cd * options.tether_diameter_m if options.tether_drag else 0.0
    values = {"mu": scenario.mu_earth_m3_s2, "R_e": scenario.earth_radius,
              "J2": J2_EARTH if options.j2 else 0.0, "lambda": lam, "l_seg": length_m / (options.n_beads + 1),
              "EA": ea, "zeta": scenario.tether_damping_ratio, "m_A": scenario.capsule_mass_kg,
              "M_s": scenario.base_mass_kg,
              "CdA_capsule": cda_c, "CdA_base": cda_b, "Cd_d_tether": cdd, "omega_E": omega_earth,
              "exit_flux": float(options.exit_flux), "beta": options.birth_beta, "r0": scenario.r0_m,
              "birth": float(lam > 0)}
    return np.array([values[n] for n in PARAM_NAMES], dtype=float)


def gravity(r, p):
    """Central + J2 acceleration at positions r (3 x B), m/s^2."""
    r2 = ca.sum1(r**2)
    rn = ca.sqrt(r2)
    z2 = r[2, :] ** 2 / r2
    c = 1.5 * p[P["J2"]] * p[P["R_e"]] ** 2 / r2
    fac = -p[P["mu"]] / (r2 * rn)
    return ca.vertcat(fac * r[0, :] * (1 + c * (1 - 5 * z2)), fac * r[1, :] * (1 + c * (1 - 5 * z2)),
                      fac * r[2, :] * (1 + c * (3 - 5 * z2)))


def masks(n: int, k):
    """(active beads b_1..b_N, head one-hot over b_1..b_{N+1}, exit one-hot and elastic mask of segments)."""
    j = ca.DM(np.arange(1, n + 1)).T
    jh = ca.DM(np.arange(1, n + 2)).T
    i = ca.DM(np.arange(0, n + 1)).T
    active = j > (n - k) + 0.5  # j >= n - k + 1
    head = ca.fabs(jh - (n - k + 1)) < 0.5
    exit_seg = ca.fabs(i - (n - k)) < 0.5
    elastic = i > (n - k) + 0.5
    return active, head, exit_seg, elastic


def body_masses(n: int, x, k, locked, p):
    """Masses of b_0 ... b_{N+1}, kg (stowed beads 0; the exit segment's line on its head while paying
    out, half on each end once locked)."""
    lam, lseg, l0 = p[P["lambda"]], p[P["l_seg"]], x[-1]
    active, head, _, _ = masks(n, k)
    exit_head = lam * l0 * (1 - locked / 2)
    beads = active * lam * lseg + head[:n] * (exit_head - lam * lseg / 2)
    capsule = p[P["m_A"]] + ca.if_else(k > 0.5, lam * lseg / 2, exit_head)
    base = p[P["M_s"]] - lam * (l0 + k * lseg - p[P["r0"]]) + locked * lam * l0 / 2
    return ca.horzcat(base, beads, capsule)


def unpack(n: int, x):
    """(positions 3 x B, velocities 3 x B) of state x."""
    b = n + 2
    return ca.reshape(x[:3 * b], 3, b), ca.reshape(x[3 * b:6 * b], 3, b)


def segment_geometry(n: int, x):
    """Chord vectors, lengths, unit vectors and length rates of the N + 1 segments."""
    pos, vel = unpack(n, x)
    d = pos[:, 1:] - pos[:, :-1]
    dv = vel[:, 1:] - vel[:, :-1]
    length = ca.sqrt(ca.sum1(d**2) + 1e-12)
    e = d * ca.repmat(1 / length, 3, 1)  # one division a segment (gcc keeps x / a exact)
    rate = ca.sum1(e * dv)
    return d, length, e, rate


def tensions(n: int, x, k, locked, tension_law, p):
    """Segment tensions (1 x (N+1)), N, and the payout rate v, m/s (see module doc)."""
    _, length, _, rate = segment_geometry(n, x)
    m = body_masses(n, x, k, locked, p)
    _, _, exit_seg, elastic = masks(n, k)
    m_in = ca.fmax(elastic * m[:-1] + (1 - elastic) * m[0], 1e-9)  # the exit's inner end rides with the base
    m_out = ca.fmax(m[1:], 1e-9)
    l0 = x[-1]
    lu = elastic * p[P["l_seg"]] + exit_seg * l0 + (1 - elastic - exit_seg)
    stiff = p[P["EA"]] / lu
    c = 2 * p[P["zeta"]] * ca.sqrt(stiff * m_in * m_out / (m_in + m_out))
    elastic_t = ca.if_else(length > lu, ca.fmax(0, stiff * (length - lu) + c * rate), 0)
    v = ca.sum2(exit_seg * rate)
    brake = tension_law - (1 - p[P["exit_flux"]]) * p[P["lambda"]] * v**2
    t = elastic * elastic_t + exit_seg * (locked * elastic_t + (1 - locked) * brake)
    return t, v


def density_drag(rho_fn, pos, vel, cda, p):
    """-1/2 rho CdA |v_r| v_r on point bodies (3 x m), N."""
    w = p[P["omega_E"]]
    v_rel = vel - ca.vertcat(-w * pos[1, :], w * pos[0, :], ca.DM.zeros(1, pos.shape[1]))
    h = ca.sqrt(ca.sum1(pos**2)) - p[P["R_e"]]
    speed = ca.sqrt(ca.sum1(v_rel**2) + 1e-12)
    return -0.5 * ca.repmat(rho_fn(h) * cda * speed, 3, 1) * v_rel


def rhs(n: int, x, k, locked, tension_law, p, rho_fn, line_tension: bool = False):
    """xdot = (V, A, l0') of the plant (module doc); ``rho_fn`` h -> rho (SX); with ``line_tension``
    (xdot, the largest line tension, N: the segments', and paying out the exit's T_b + lambda v^2)."""
    b = n + 2
    pos, vel = unpack(n, x)
    _, length, e, _ = segment_geometry(n, x)
    t, v = tensions(n, x, k, locked, tension_law, p)
    active, head, exit_seg, elastic = masks(n, k)
    seg_on = elastic + exit_seg
    pull = e * ca.repmat(t, 3, 1)
    force = ca.horzcat(pull, ca.DM.zeros(3, 1)) - ca.horzcat(ca.DM.zeros(3, 1), pull)
    # drag on segments (normal component at the midpoint, half to each end)
    mid = 0.5 * (pos[:, 1:] + pos[:, :-1])
    vmid = 0.5 * (vel[:, 1:] + vel[:, :-1])
    w = p[P["omega_E"]]
    vr = vmid - ca.vertcat(-w * mid[1, :], w * mid[0, :], ca.DM.zeros(1, n + 1))
    vn = vr - e * ca.repmat(ca.sum1(vr * e), 3, 1)
    h_mid = ca.sqrt(ca.sum1(mid**2)) - p[P["R_e"]]
    seg_drag = -0.5 * ca.repmat(rho_fn(h_mid) * p[P["Cd_d_tether"]] * length * seg_on
                                * ca.sqrt(ca.sum1(vn**2) + 1e-12), 3, 1) * vn
    force = force + 0.5 * (ca.horzcat(seg_drag, ca.DM.zeros(3, 1)) + ca.horzcat(ca.DM.zeros(3, 1), seg_drag))
    ends = ca.horzcat(pos[:, 0], pos[:, -1]), ca.horzcat(vel[:, 0], vel[:, -1])
    body_drag = density_drag(rho_fn, *ends, ca.horzcat(p[P["CdA_base"]], p[P["CdA_capsule"]]), p)
    force[:, 0] += body_drag[:, 0]
    force[:, -1] += body_drag[:, 1]
    # the head's recoil: mass taken up at lambda v from the spool at rest on the base
    m = body_masses(n, x, k, locked, p)
    hd = ca.horzcat(0, head)
    v_head = ca.sum2(vel * ca.repmat(hd, 3, 1))
    recoil = -(1 - locked) * p[P["lambda"]] * v * (v_head - vel[:, 0])
    force = force + recoil @ hd
    stowed = ca.horzcat(0, 1 - active, 0)
    g = gravity(pos, p)
    a_base = g[:, 0] + (force[:, 0] + ca.sum2(force * ca.repmat(stowed, 3, 1))) / m[0]
    on = 1 - stowed
    acc = ca.repmat(on, 3, 1) * (g + force * ca.repmat(1 / (m + stowed), 3, 1)) + a_base @ stowed
    acc[:, 0] = a_base
    a_head = ca.sum2(acc * ca.repmat(hd, 3, 1))
    acc = acc + (_paying_head(n, x, k, v, pos, vel, hd, m, g, force, a_base, p) - a_head) @ hd * (1 - locked)
    xdot = ca.vertcat(ca.reshape(vel, 3 * b, 1), ca.reshape(acc, 3 * b, 1), (1 - locked) * v)
    return (xdot, ca.mmax(t + exit_seg * (1 - locked) * p[P["lambda"]] * v**2)) if line_tension else xdot


def _paying_head(n, x, k, v, pos, vel, hd, m, g, force, a_base, p):
    """The head's acceleration while paying out, the exit segment's line (mass lambda l0) a straight rod
    from the deployer: its material slides out at v (all of it moves axially with the head) and turns
    with the chord (lateral velocity linear along it).  Newton on head + rod, with the rod's
    acceleration field a(s) = a_b + v' e + 2 v e' + s rho e'' (s in [0, 1], rho the chord):

        m_H a_H + lambda l0 a(1/2) = F_H + m_h g_H + lambda l0 g(mid) - (T_b + lambda v^2) e,

    (m_h the head's own mass, m_H = m_h + lambda l0, F_H the elastic pull), with
    rho e'' = -|w_perp|^2 / rho e + (a_H - a_b)_perp - 2 v w_perp / rho (w = v_H - v_b), gives an axial
    mass m_H, a lateral one m_H - lambda l0 / 2 (half the rod moves with the base), gravity at mid."""
    lam, l0 = p[P["lambda"]], x[-1]
    x_head, v_head, g_h, f_h = (ca.sum2(a * ca.repmat(hd, 3, 1)) for a in (pos, vel, g, force))
    rho = ca.norm_2(x_head - pos[:, 0]) + 1e-9
    e = (x_head - pos[:, 0]) / rho
    w = v_head - vel[:, 0]
    w_perp = w - e * ca.dot(e, w)
    m_h = ca.sum2(m * hd)
    f = (f_h + m_h * g_h + lam * l0 * (gravity(0.5 * (x_head + pos[:, 0]), p) - g_h)
         - lam * l0 / (2 * rho) * ca.sumsqr(w_perp) * e + lam * v * w_perp * (1 - l0 / rho)
         - lam * l0 / 2 * (a_base - e * ca.dot(e, a_base)))
    f_par = e * ca.dot(e, f)
    return f_par / m_h + (f - f_par) / (m_h - lam * l0 / 2)


def centre_of_mass(n: int, x, k, locked, p):
    """(R_cm, V_cm) of all bodies."""
    (pos, vel), m = unpack(n, x), body_masses(n, x, k, locked, p)
    total = ca.sum2(m)
    return ca.sum2(pos * ca.repmat(m, 3, 1)) / total, ca.sum2(vel * ca.repmat(m, 3, 1)) / total


def swing_angle(n: int, x, k, locked, p):
    """In-plane angle of the base-to-capsule chord from the local vertical of the centre of mass, rad.

    theta < 0 with the capsule ahead of the base (the package's sign, :mod:`models.tether`).
    """
    pos, _ = unpack(n, x)
    r_cm, v_cm = centre_of_mass(n, x, k, locked, p)
    xh = r_cm / ca.norm_2(r_cm)
    vt = v_cm - xh * ca.dot(v_cm, xh)
    yh = vt / ca.norm_2(vt)
    rho = pos[:, -1] - pos[:, 0]
    return ca.atan2(-ca.dot(rho, yh), -ca.dot(rho, xh))


def invariants(n: int, x, k, p):
    """(energy J: kinetic + central potential + elastic, angular momentum vector kg m^2/s) of all bodies
    on a locked line."""
    (pos, vel), m = unpack(n, x), body_masses(n, x, k, 1.0, p)
    kin = 0.5 * ca.sum2(m * ca.sum1(vel**2))
    pot = -p[P["mu"]] * ca.sum2(m / ca.sqrt(ca.sum1(pos**2)))
    _, length, _, _ = segment_geometry(n, x)
    _, _, exit_seg, elastic = masks(n, k)
    lu = elastic * p[P["l_seg"]] + exit_seg * x[-1] + (1 - elastic - exit_seg)
    stretch = ca.fmax(length - lu, 0) * (elastic + exit_seg)
    strain = 0.5 * ca.sum2(p[P["EA"]] / lu * stretch**2)
    return kin + pot + strain, ca.sum2(ca.cross(pos, vel * ca.repmat(m, 3, 1), 1))


def initial_state(n: int, p: np.ndarray, radius_m: float, inclination: float, u0: float,
                  out_of_plane: float, length0_m: float, in_plane: float = 0.0) -> tuple[np.ndarray, int]:
    """(x0, k0): the line of length ``length0_m`` below the base (tilted ``out_of_plane`` rad out of
    the orbit plane, ``in_plane`` rad from the vertical in it), the centre of mass on the circular orbit
    of ``radius_m`` (inclination and argument of latitude ``u0``, rad), every body co-rotating with the
    orbital frame (the paper's start: V_r = 0, V_theta = 0).  Beads already out: as many as the birth
    rule leaves the exit segment in [beta l_seg, (1 + beta) l_seg] (none for a massless line)."""
    mu, lseg, beta = p[P["mu"]], p[P["l_seg"]], p[P["beta"]]
    k0 = int(min(n, max(0, np.ceil(length0_m / lseg - 1 - beta)))) if p[P["birth"]] > 0 else 0
    l0 = length0_m - k0 * lseg
    ci, si = np.cos(inclination), np.sin(inclination)
    xh = np.array([np.cos(u0), ci * np.sin(u0), si * np.sin(u0)])
    yh = np.array([-np.sin(u0), ci * np.cos(u0), si * np.cos(u0)])
    hh = np.cross(xh, yh)
    d = np.cos(out_of_plane) * (-np.cos(in_plane) * xh - np.sin(in_plane) * yh) + np.sin(out_of_plane) * hh
    s = np.zeros(n + 2)
    s[n + 2 - k0 - 1:n + 1] = l0 + lseg * np.arange(k0)
    s[-1] = length0_m
    x_sym, k_sym = ca.SX.sym("x", 6 * (n + 2) + 1), ca.SX.sym("k")
    masses = np.array(ca.Function("m", [x_sym, k_sym], [body_masses(n, x_sym, k_sym, 1.0, p)])(
        np.r_[np.zeros(6 * (n + 2)), l0], k0)).ravel()
    r_cm, v_cm = radius_m * xh, np.sqrt(mu / radius_m) * yh
    base = r_cm - d * (masses @ s) / masses.sum()
    pos = base[:, None] + d[:, None] * s[None, :]
    rate = np.sqrt(mu / radius_m**3) * hh
    vel = v_cm[:, None] + np.cross(rate, (pos - r_cm[:, None]).T).T
    return np.r_[pos.T.ravel(), vel.T.ravel(), l0], k0
