"""Study scripts of the package: one module per table or figure group of a paper.

``python -m studies list`` shows them.  Each module registers its studies (and
single-case commands) on import; :func:`load_all` imports them all.
"""

from importlib import import_module

STUDY_MODULES = (
    "studies.circular",
    "studies.deorbit",
    "studies.dispersion",
    "studies.lowthrust",
    "studies.elliptic",
    "studies.optimal",
)


def load_all() -> None:
    """Import every study module so that its studies are registered."""
    for name in STUDY_MODULES:
        import_module(name)
