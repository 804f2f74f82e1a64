"""ipoc_cosim.checks: the one set of number checks (real, finite, > 0, >= 0) every layer uses."""
from __future__ import annotations

import math
from fractions import Fraction

import numpy as np
import pytest

from ipoc_cosim import checks
from ipoc_cosim.errors import InputError, SystemSpecError


@pytest.mark.parametrize("value", [0, 1, -2.5, np.float64(0.1), np.float32(2), np.int64(-3), Fraction(1, 3)])
def test_real_numbers(value):
    assert checks.is_real(value)
    assert checks.finite(value, "x") == float(value) and type(checks.finite(value, "x")) is float


@pytest.mark.parametrize("value", [True, np.True_, "1.0", None, [1.0], np.array(1.0), 1 + 0j])
def test_not_real_numbers(value):
    assert not checks.is_real(value)
    with pytest.raises(InputError, match=r"^x must be a finite number, got "):
        checks.finite(value, "x")


@pytest.mark.parametrize("value", [math.inf, -math.inf, math.nan, np.float64("nan")])
def test_finite_refuses_inf_and_nan(value):
    with pytest.raises(InputError) as e:
        checks.finite(value, "stop_time", "s")
    assert str(e.value) == f"stop_time must be a finite number (s), got {'nan' if value != value else repr(float(value))}"


@pytest.mark.parametrize("check, good, bad, text", [
    (checks.positive, 1e-300, 0.0, "step must be a finite number > 0 s, got 0.0"),
    (checks.positive, 2, -1, "step must be a finite number > 0 s, got -1"),
    (checks.non_negative, 0.0, -1e-300, "step must be a finite number >= 0 s, got -1e-300"),
])
def test_bounds(check, good, bad, text):
    assert check(good, "step", "s") == good
    with pytest.raises(InputError) as e:
        check(bad, "step", "s")
    assert str(e.value) == text


def test_the_error_class_is_the_callers():
    with pytest.raises(SystemSpecError):
        checks.positive(0, "step", "s", error=SystemSpecError)


def test_finite_or_none_is_for_json():
    assert checks.finite_or_none(1.5) == 1.5
    assert checks.finite_or_none(math.inf) is None and checks.finite_or_none(math.nan) is None


def test_the_layers_share_one_message():
    # the design core, the master and the run's horizon check all say it the same way
    from ipoc_cosim.cosim.master import _check_step
    from ipoc_cosim.experiment import check_horizon
    from ipoc_cosim.params import Params

    with pytest.raises(InputError, match=r"^m0 must be a finite number > 0 kg, got 0$"):
        Params(m0=0, m1=0.3, l=0.3)
    with pytest.raises(SystemSpecError, match=r"^step must be a finite number > 0 s, got -0.1$"):
        _check_step(-0.1)
    with pytest.raises(InputError, match=r"^step must be a finite number > 0 s, got 0$"):
        check_horizon(20.0, 0)


@pytest.mark.parametrize("bad", [0, -1, True, 2.0, "3", None])
def test_positive_int_refuses_what_is_not_an_int_of_at_least_one(bad):
    from ipoc_cosim.checks import positive_int

    with pytest.raises(InputError, match=r"^--workers must be an integer >= 1, got "):
        positive_int(bad, "--workers")
    assert positive_int(3, "--workers") == 3


def test_one_line_joins_the_lines_and_cuts_at_the_limit():
    from ipoc_cosim.errors import one_line

    assert one_line("  first\n\n second \n") == "first | second"
    assert one_line(ValueError("a\nb")) == "a | b" and one_line("   ") == ""
    assert one_line("x" * 10, 5) == "xxxx…" and one_line("x" * 5, 5) == "xxxxx"
