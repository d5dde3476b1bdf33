"""Which compiled block flies each column of a massive-plant flight, one block at a time.

A flight (:mod:`ocp.problems.massive_flight`) holds a step state per column (sample) and calls
:func:`advance` until the cut.  To the final lock a column flies the general step of
:mod:`ocp.problems.massive_step` with as few beads as are out plus two (:func:`levels`: while k beads
are out, the N - k stowed ones only ride with the base, so the step of m >= k + 2 beads flies the same
line, with the same l_seg, masses, reel and events, at about (m + 2) / (N + 2) of the cost); after it the
locked block of :mod:`ocp.problems.massive_locked`, entered once with theta_K, the swing rate at the
lock and the step at the exit segment's actual length.  On the paper's 400 km relay flight (20 beads)
the pay-out blocks at 1-3, 4-8, 9-13 and 14-20 beads out (steps of 5, 10, 15 and 20) are 89, 66, 42 and
73 of 270 (and 114 locked).
"""

from __future__ import annotations

from functools import lru_cache

import casadi as ca
import numpy as np

from models import massive
from ocp.problems import massive_locked
from ocp.problems.massive_step import AUX, EXTRA, block, layout, step_size


def levels(n: int) -> tuple[int, ...]:
    """The bead counts of the steps that fly a line of n beads, smallest first, ending with n: n // 4,
    n // 2 and 3 n // 4 as well from n = 12 beads on.  While k beads are out, the stowed ones only ride with
    the base, so the general step of m >= k + 2 beads (the base, the last m beads, the capsule; the same
    l_seg, masses, reel and events) flies the same line at about (m + 2) / (n + 2) of the cost; two free
    beads leave room for the births of a block (one every l_seg / v, more than a block's 9 s)."""
    return tuple(m for m in (n // 4, n // 2, 3 * n // 4) if n >= 12) + (n,)


@lru_cache(maxsize=None)
def _rows(n: int, m: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """(the rows of an n-bead step state that make the m-bead one: the base, beads n - m + 1 ... n and the
    capsule, their positions, velocities and rates, l0, AUX; the rows of the stowed beads 1 ... n - m that
    the m-bead step leaves out; the base's rows they copy, riding with it)."""
    b, nphys = n + 2, 6 * (n + 2) + 1
    at = nphys + len(AUX)
    bodies = [0, *range(n - m + 1, n + 2)]

    def xyz(start, of):
        return [start + 3 * j + c for j in of for c in range(3)]

    rows = xyz(0, bodies) + xyz(3 * b, bodies) + [6 * b, *range(nphys, at)] + xyz(at, bodies) + [at + 3 * b]
    stowed = range(1, n - m + 1)
    dst = xyz(0, stowed) + xyz(3 * b, stowed) + xyz(at, stowed)
    src = [start + c for start in (0, 3 * b, at) for _ in stowed for c in range(3)]
    return np.array(rows), np.array(dst, dtype=int), np.array(src, dtype=int)


def build(n: int, law: ca.Function, atm: tuple) -> None:
    """Compile (or load) every block a flight of n beads may call: the general steps of :func:`levels`
    and the locked block."""
    for m in levels(n):
        block(m, law, atm)
    massive_locked.block(n, law, atm)


def advance(n: int, law: ca.Function, atm: tuple, X: np.ndarray, pa: np.ndarray, switched: np.ndarray,
             threads: int) -> None:
    """One block of every column of the step states X (their parameters pa), in place: a column past the
    final lock flies the locked block (:mod:`ocp.problems.massive_locked`), the others the general step of
    the fewest beads that holds theirs (:func:`levels`).  A column entering the locked phase (``switched``
    False) first gets theta_K, its swing rate at the lock (:func:`~ocp.problems.massive_locked.lock_swing`)
    and its ``h_locked`` at its exit segment's actual length (:func:`ocp.problems.massive_step.step_size`)."""
    npl = len(massive.PARAM_NAMES)
    nphys, at = layout(n, law.size1_in(3))[0], npl + law.size1_in(3) + EXTRA.index("h_locked")
    locked = massive_locked.is_locked(X, nphys)
    new = np.nonzero(locked & ~switched)[0]
    if new.size:  # theta_K, the swing rate at the lock and the cut's first theta; the locked step
        swing = massive_locked.lock_swing(n, law, atm)
        i = {a: nphys + AUX.index(a) for a in ("t", "k", "theta_K", "dtheta_lock", "th_prev")}
        theta, rate = (np.asarray(v).ravel() for v in swing.map(new.size)(
            X[:nphys, new], X[i["t"], new], X[i["k"], new], pa[:, new]))
        X[i["theta_K"], new], X[i["dtheta_lock"], new], X[i["th_prev"], new] = theta, rate, theta
        for j in new:
            pa[at, j] = step_size(pa[:npl, j], n, X[nphys - 1, j])
    switched |= locked
    cols = np.nonzero(locked)[0]
    if cols.size:
        locked_block = massive_locked.block(n, law, atm, cols.size, threads)
        X[:, cols] = np.asarray(locked_block(X[:, cols], pa[:, cols]))
    beads, level = X[nphys + AUX.index("k")], np.full(X.shape[1], n)
    for m in levels(n)[-2::-1]:
        level[beads <= m - 2] = m
    for m in levels(n):
        cols = np.nonzero(~locked & (level == m))[0]
        if not cols.size:
            continue
        step_block = block(m, law, atm, cols.size, threads)[0]
        if m == n:
            X[:, cols] = np.asarray(step_block(X[:, cols], pa[:, cols]))
            continue
        rows, dst, src = _rows(n, m)
        X[np.ix_(rows, cols)] = np.asarray(step_block(X[np.ix_(rows, cols)], pa[:, cols]))
        X[np.ix_(dst, cols)] = X[np.ix_(src, cols)]
