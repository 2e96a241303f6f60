"""The numpy twin (`ssct_drjit.testing.numpy_tracer`) says, for every TraceParams field, whether it
follows it, and refuses the settings it does not follow instead of ignoring them."""
import numpy as np
import pytest

import ssct_drjit
from ssct_drjit import SSCTError

ssct_drjit.use_variant()

from ssct_drjit.testing import numpy_tracer as nt  # noqa: E402
from ssct_drjit.trace import TraceParams  # noqa: E402
from synthetic import floor_wall  # noqa: E402


def test_every_field_is_declared_once():
    declared = [*nt.FOLLOWED, *nt.ONLY, *nt.UNUSED]
    assert sorted(declared) == sorted(TraceParams.field_names())
    defaults = TraceParams()
    assert all(getattr(defaults, name) == value for name, value in nt.ONLY.items())


@pytest.mark.parametrize("kw", [{"method": "sssr"}, {"method": "sssr", "rays": 4},
                                {"method": "sssr", "resolve": "ratio"}, {"fallback": "probe"},
                                {"depth_filter": "edge"}, {"layers": 2}])
def test_a_setting_it_does_not_follow_is_refused(kw):
    field = next(iter(kw))
    with pytest.raises(SSCTError, match=f"^{field}: the numpy twin traces {field}="):
        nt.np_trace(floor_wall(8, 6), TraceParams(**kw))


@pytest.mark.parametrize("kw", [{"ray_seed": 7}, {"probe_parallax": False}])
def test_unused_fields_leave_the_result_unchanged(kw):
    g = floor_wall(12, 8)
    a, b = nt.np_trace(g, TraceParams()), nt.np_trace(g, TraceParams(**kw))
    assert a.hit.any()
    for name in ("reflection", "confidence", "hit_u", "hit_v", "steps", "traced"):
        np.testing.assert_array_equal(getattr(a, name), getattr(b, name))
