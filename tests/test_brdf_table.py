"""GGX albedo table (Mitsuba's roughconductor): agreement with the sampled GBuffer albedo,
its use by load_gbuffer when glossy_albedo is missing, and the usual input cases."""
import numpy as np
import pytest

import ssct_drjit
from ssct_drjit import SSCTError

mi = ssct_drjit.use_variant()

from ssct_drjit.optics import brdf_table  # noqa: E402
from ssct_drjit.base.exr import write_exr  # noqa: E402
from ssct_drjit.gbuffer import load_gbuffer, render_gbuffer, save_gbuffer  # noqa: E402
from ssct_drjit.scenes import load_scene  # noqa: E402
from ssct_drjit.trace import TraceParams, trace  # noqa: E402


@pytest.fixture(scope="module")
def spheres():
    # roughconductor floor, 'none', alpha 0.1, F0 0.75; many albedo samples: low noise
    return render_gbuffer(load_scene("spheres", roughness=0.1), 32, 32, direct_spp=2, albedo_spp=128)


def _without_glossy_albedo(g, tmp_path):
    ch = {k: v for k, v in g.channels().items() if not k.startswith("glossy_albedo.")}
    return write_exr(tmp_path / "external.exr", ch, {"ssct.camera": g.camera.to_json()})


def test_table_matches_sampled_albedo_on_the_spheres_floor(spheres, tmp_path):
    """Measured (32x32, 128 albedo spp, 464 floor px): mean |rel. error| 1.3% (median 1.0%,
    max 6.7%: the GBuffer's sample noise), bias of the mean +0.8%; the table's own
    interpolation error at alpha 0.1, mu 0.15..0.6 is < 0.6% (vs 16384 stratified samples)."""
    g = spheres
    floor = g.surface_mask & (g.glossy_albedo.max(-1) > 0)
    assert floor.sum() > 200 and np.allclose(g.roughness[floor], 0.1) and np.allclose(g.f0[floor], 0.75)
    g2 = load_gbuffer(_without_glossy_albedo(g, tmp_path))
    assert g2.meta["glossy_albedo_source"] == "table"
    tab, smp = g2.glossy_albedo[floor].astype(np.float64), g.glossy_albedo[floor].astype(np.float64)
    rel = np.abs(tab - smp).max(-1) / smp.max(-1)
    assert rel.mean() < 0.02, rel.mean()
    assert abs(tab.mean() / smp.mean() - 1) < 0.02
    assert (g2.glossy_albedo[~g.surface_mask] == 0).all()


def test_gbuffer_without_glossy_albedo_loads_and_traces(spheres, tmp_path):
    g = spheres
    g2 = load_gbuffer(_without_glossy_albedo(g, tmp_path))
    p = TraceParams()
    a, b = trace(g, p), trace(g2, p)
    assert b.hit.sum() > 50 and np.isfinite(b.reflection).all()
    both = a.hit & b.hit
    assert both.sum() > 0.9 * a.hit.sum()
    rel = np.abs(a.reflection[both] - b.reflection[both]).sum() / a.reflection[both].sum()
    assert rel < 0.03, rel


def test_a_file_with_glossy_albedo_keeps_it(spheres, tmp_path):
    g = load_gbuffer(save_gbuffer(spheres, tmp_path / "g.exr"))
    assert "glossy_albedo_source" not in g.meta
    assert np.array_equal(g.glossy_albedo, spheres.glossy_albedo)


@pytest.mark.parametrize("drop,missing", [(("glossy_albedo.G",), "glossy_albedo.G"),
                                          (("glossy_albedo.R", "glossy_albedo.G", "glossy_albedo.B",
                                            "roughness"), "glossy_albedo.R"),
                                          (("glossy_albedo.R", "glossy_albedo.G", "glossy_albedo.B",
                                            "f0.B"), "glossy_albedo.R")])
def test_incomplete_files_still_name_the_missing_channel(spheres, tmp_path, drop, missing):
    ch = {k: v for k, v in spheres.channels().items() if k not in drop}
    path = write_exr(tmp_path / "bad.exr", ch, {"ssct.camera": spheres.camera.to_json()})
    with pytest.raises(SSCTError, match=f"channel '{missing}' is missing"):
        load_gbuffer(path)


def test_directional_albedo_values_shapes_and_nan():
    a, b = brdf_table.table()
    assert a.shape == b.shape == (brdf_table.N_ALPHA, brdf_table.N_MU)
    assert np.abs(b).max() == 0                                   # 'none': albedo = F0 * A
    # smooth limit: a mirror reflects F0; rougher lobes lose energy at normal incidence
    np.testing.assert_allclose(brdf_table.directional_albedo(0.0, 0.7, [0.9, 0.5, 0.1]),
                               [0.9, 0.5, 0.1], rtol=1e-5)
    e = brdf_table.directional_albedo(np.array([0.1, 0.5, 1.0]), np.ones(3), np.ones((3, 3)))[:, 0]
    assert 1.0 >= e[0] > e[1] > e[2] > 0.2
    # at the nodes the lookup returns the table; F0 enters linearly
    i, j = 7, 11
    alpha, mu = brdf_table.alpha_nodes()[i], brdf_table.mu_nodes()[j]
    np.testing.assert_allclose(brdf_table.directional_albedo(alpha, mu, [1.0, 0.5, 0.0]),
                               [a[i, j], 0.5 * a[i, j], 0.0], rtol=1e-6, atol=1e-7)
    # n-d input
    out = brdf_table.directional_albedo(np.full((2, 4, 5), 0.2), np.full((2, 4, 5), 0.5),
                                        np.full((2, 4, 5, 3), 0.6))
    assert out.shape == (2, 4, 5, 3) and out.dtype == np.float32 and np.ptp(out) == 0
    # NaN input: treated as alpha 0 / grazing, never NaN out
    out = brdf_table.directional_albedo(np.array([np.nan, 0.2]), np.array([0.5, np.nan]), np.ones((2, 3)))
    assert np.isfinite(out).all()


def test_the_committed_table_is_what_mitsuba_tabulates_here():
    """brdf_table_data.py (committed, the same on every CPU) against the table Mitsuba's BSDF
    gives on this CPU: they differ by the float32 rounding of an instruction set (0 here,
    about 1e-7 for another rsqrt; a changed BSDF, node grid or estimator moves entries by orders of magnitude more)."""
    import ssct_drjit
    ssct_drjit.use_variant()
    a, b = brdf_table.table()
    ta, tb = brdf_table.tabulate()
    assert a.shape == ta.shape == (brdf_table.N_ALPHA, brdf_table.N_MU) and b.shape == tb.shape
    assert np.abs(a - ta).max() <= 1e-5 and np.abs(b - tb).max() <= 1e-5
    assert not a.flags.writeable                 # the process's one table cannot be changed by a caller
