"""The compile cache (ocp/jit.py): a library is reused only for the same function source."""

import shutil

import casadi as ca
import pytest

from ocp import jit


@pytest.mark.skipif(shutil.which("gcc") is None, reason="needs gcc")
def test_two_functions_of_one_name_get_their_own_libraries(tmp_path, monkeypatch):
    monkeypatch.setenv("TLO_JIT_CACHE", str(tmp_path))
    x = ca.SX.sym("x")
    double, triple = (jit.compiled(ca.Function("same_name", [x], [c * x])) for c in (2, 3))
    assert double.native and triple.native and double.library != triple.library
    assert float(double.function(1.5)) == 3.0 and float(triple.function(1.5)) == 4.5
    again = jit.compiled(ca.Function("same_name", [x], [2 * x]))
    assert again.library == double.library and again.compile_time_s == 0.0
