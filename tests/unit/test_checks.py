"""The shared scalar checks: what they accept and the messages they give."""

from __future__ import annotations

import math

import pytest

from robochlam_nodes.checks import require_above_zero, require_finite, require_positive


@pytest.mark.parametrize("bad", [0.0, -1.0, math.nan, math.inf])
def test_require_above_zero_names_the_field_and_unit(bad):
    with pytest.raises(ValueError, match=rf"^window_s must be > 0 s, got {bad}$"):
        require_above_zero("window_s", bad, "s")


def test_require_above_zero_without_a_unit_has_no_stray_space():
    with pytest.raises(ValueError, match=r"^rate must be > 0, got 0$"):
        require_above_zero("rate", 0)


def test_require_above_zero_returns_the_value_as_a_float():
    value = require_above_zero("period_s", 2, "s")
    assert value == 2.0 and isinstance(value, float)


def test_a_dimensionless_field_has_no_stray_space_in_the_message():
    with pytest.raises(ValueError, match=r"^rate must be a finite number > 0, got 0.0$"):
        require_positive("rate", 0)
    with pytest.raises(ValueError, match=r"^ell must be a finite number, got inf$"):
        require_finite("ell", math.inf)


def test_require_positive_and_finite_keep_their_messages():
    with pytest.raises(ValueError, match=r"^length_m must be a finite number > 0 m, got -1.0$"):
        require_positive("length_m", -1.0, "m")
    with pytest.raises(ValueError, match=r"^phase_rad must be a finite number rad, got nan$"):
        require_finite("phase_rad", math.nan, "rad")
