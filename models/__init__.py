"""Physics of the two studies: constants, orbits, tether, capsule entry, low thrust.

Everything here is SI (m, s, kg, N, rad). Degrees and km appear only in names that
say so (``altitude_km``, ``entry_angle_deg``) at the package's edges.
"""
