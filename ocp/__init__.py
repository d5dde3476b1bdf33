"""Numerical methods written against any CasADi dynamics f(x, u, p) -> xdot.

Integrators, the Newton/Ipopt root solve with honest statistics, the relay-law
boundary value problem, and (see :mod:`ocp.shooting`) direct multiple shooting.
"""
