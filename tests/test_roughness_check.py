"""`scenes.check_roughness`: the one [0, 1] check of a GGX alpha, its one-line message naming the parameter."""
import math

import pytest

from ssct_drjit.base.errors import SSCTError
from ssct_drjit.scenes import check_roughness


def test_alphas_in_range_pass_as_floats_and_none_stays_none():
    assert check_roughness(None) is None
    assert check_roughness(0) == 0.0 and isinstance(check_roughness(1), float)
    assert check_roughness("0.25", "x") == 0.25


@pytest.mark.parametrize("bad", [-0.1, 1.5, math.nan, math.inf, "rough"])
def test_a_bad_alpha_raises_one_line_naming_where(bad):
    with pytest.raises(SSCTError) as e:
        check_roughness(bad, "--roughness-values")
    msg = str(e.value)
    assert msg.startswith("--roughness-values: must lie in [0, 1] (a GGX alpha), got ") and "\n" not in msg
    with pytest.raises(SSCTError, match=r"^--roughness: "):
        check_roughness(bad)
