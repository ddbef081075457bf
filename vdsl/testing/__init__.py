"""vdsl.testing: property-based checks of a script's fields (docs/testing.md).

    import vdsl, vdsl.testing as vt
    f = vdsl.load("pyro.vol").field("pyro", backend="c", precision="float64")
    vt.assert_gradient(f, pts)            # symbolic gradient vs Richardson central differences
    vt.assert_backends_agree(prog, "pyro", pts)
    vt.assert_sdf(prog.field("ball"), pts)

Modules: kinks.py (where a field is not smooth), bounds.py (where to test it), checks.py (the
checks), strategies.py (hypothesis strategies), embedded.py (a user's compiled library).
"""
from vdsl.testing.bounds import field_bounds, uniform_points
from vdsl.testing.checks import (AgreementResult, GradientResult, SdfResult, assert_backends_agree,
                                 assert_gradient, assert_sdf, check_backends_agree, check_gradient,
                                 check_sdf)
from vdsl.testing.kinks import Kinks, distance_to_kinks, kinks

_STRATEGIES = ("expressions", "ir_expressions", "point_arrays", "points", "programs")


def __getattr__(name):
    """The hypothesis strategies load on first use: the checks work without hypothesis."""
    if name in _STRATEGIES:
        from vdsl.testing import strategies
        return getattr(strategies, name)
    raise AttributeError(f"module 'vdsl.testing' has no attribute {name!r}")


__all__ = ["AgreementResult", "GradientResult", "Kinks", "SdfResult", "assert_backends_agree",
           "assert_gradient", "assert_sdf", "check_backends_agree", "check_gradient", "check_sdf",
           "distance_to_kinks", "expressions", "field_bounds", "ir_expressions", "kinks",
           "point_arrays", "points", "programs", "uniform_points"]
