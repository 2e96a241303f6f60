"""Temporal error (issue 27, `ssct_drjit/measure/temporal.py`): reprojection by the GBuffer's positions
is exact for a known camera motion, disocclusions are masked, and the temporal error of a
static camera is the reference noise floor."""
import numpy as np

from ssct_drjit.gbuffer.camera import Camera
from ssct_drjit.measure.temporal import Reprojection, path_summary, reproject, temporal_score, warp

W, H = 64, 48


def _camera(x=0.0):
    m = np.eye(4)
    m[0, 3] = x
    return Camera(m, 60.0, 0.05, 100.0, W, H)


def test_a_sideways_move_reprojects_a_wall_by_its_parallax():
    """Frame t - 1 at the origin, frame t moved by d along view x (left): a wall z = 5 seen at
    pixel u in frame t was at u - W d / (2 * 5 * tan(fov_x / 2)) in frame t - 1."""
    d = 0.01
    depth = np.full((H, W), 5.0)
    r = reproject(depth, _camera(d), depth, _camera(0.0))
    px, py = _camera().pixel_grid()
    shift = W * d / (2 * 5.0 * _camera().tan_half_fov_x)
    np.testing.assert_allclose(r.u, px - shift, atol=1e-9)
    np.testing.assert_allclose(r.v, py, atol=1e-9)
    assert r.valid[:, 1:].all() and (r.valid[:, 0] == (px[:, 0] - shift >= 0)).all()


def test_bilinear_warp_is_exact_on_a_linear_image():
    py, px = np.mgrid[0:H, 0:W] + 0.5
    img = 0.3 * px - 0.2 * py + 1.0
    rng = np.random.default_rng(0)
    u = rng.uniform(1.0, W - 1.0, (H, W))
    v = rng.uniform(1.0, H - 1.0, (H, W))
    out = warp(img, Reprojection(u, v, np.ones((H, W), bool)))
    np.testing.assert_allclose(out, 0.3 * u - 0.2 * v + 1.0, atol=1e-9)


def test_a_revealed_background_is_masked_as_disoccluded():
    """A box z = 2 in front of a wall z = 5 moves with the camera: the wall pixels beside it
    that it hid in frame t - 1 are not valid; the rest of the wall is."""
    before = np.full((H, W), 5.0)
    before[:, 20:40] = 2.0
    after = np.full((H, W), 5.0)
    after[:, 20:40] = 2.0
    d = 0.1                                   # the camera moves left: the box moves right on screen
    r = reproject(after, _camera(d), before, _camera(0.0))
    shift_wall = W * d / (2 * 5.0 * _camera().tan_half_fov_x)
    shift_box = W * d / (2 * 2.0 * _camera().tan_half_fov_x)
    assert shift_box > shift_wall + 1
    u_prev_wall = np.arange(W) + 0.5 - shift_wall
    hidden = (u_prev_wall >= 20) & (u_prev_wall < 40) & ~((np.arange(W) >= 20) & (np.arange(W) < 40))
    assert hidden.any()
    assert not r.valid[:, hidden].any()
    far = (np.arange(W) > 45) & (u_prev_wall >= 0)
    assert r.valid[:, far].all()


def test_a_static_camera_scores_the_noise_floor():
    """Every frame identical, a deterministic method, two independent references with known
    variance: the temporal error is |dR|^2, whose expectation is the floor (within its
    statistical error over 64x48x3 values); flicker 0."""
    rng = np.random.default_rng(1)
    truth = rng.uniform(0.2, 2.0, (H, W, 3))
    var = (0.05 * truth) ** 2
    r0 = truth + rng.normal(0, 1, truth.shape) * np.sqrt(var)
    r1 = truth + rng.normal(0, 1, truth.shape) * np.sqrt(var)
    depth = np.full((H, W), 5.0)
    rp = reproject(depth, _camera(), depth, _camera())
    test = truth * 0.9
    s = temporal_score(test, test, r1, r0, var, var, rp, np.ones((H, W), bool))
    assert s.flicker < 1e-20 and s.pixels == H * W     # the identity reprojection, to float rounding
    assert abs(s.error / s.floor - 1.0) < 0.05
    assert np.isclose(s.error, s.ref_change, rtol=1e-12)


def test_path_summary():
    assert path_summary([1.0, 2.0, float("nan"), 3.0]) == {"mean": 2.0, "p95": 2.9, "max": 3.0}


def test_the_filter_verdict_reads_the_difference_against_both_references():
    """Gaussian - MIP measured against each reference: decided where the two agree in sign and
    their mean exceeds their disagreement; without second references, against the floor; equal
    below 5% of the larger error above the floor."""
    from ssct_drjit.report.temporal import filter_verdict as _verdict
    nan = float("nan")
    assert _verdict(1.0, 0.8, 5.0, 1.02, 0.83) == "Gaussian"        # far below the floor, yet the same twice
    assert _verdict(0.8, 1.0, 5.0, 0.83, 1.02) == "MIP"
    assert _verdict(1.0, 0.8, 0.0, 1.0, 1.1) == "within the noise"   # the references disagree on the sign
    assert _verdict(1.0, 0.9, 0.0, 1.0, 0.98) == "within the noise"  # |D1 + D2| / 2 = 0.06 <= |D1 - D2| = 0.08
    assert _verdict(1.0, 0.8, 0.1, nan, nan) == "Gaussian" and _verdict(1.0, 0.8, 0.3, nan, nan) == "within the noise"
    # beyond the noise but under 5% of the larger part above the floor (0.5): equal
    assert _verdict(1.0, 0.98, 0.5, 1.0, 0.98) == "equal" and _verdict(1.0, 0.97, 0.5, 1.0, 0.97) == "Gaussian"
    assert _verdict(nan, 0.8, 0.1) == "-"


def test_the_temporal_answer_counts_its_verdicts():
    import pandas as pd

    from ssct_drjit.report.temporal import temporal_answer_md
    rows = []
    for scene, (m, g, m2, g2) in {"a": (2.0, 1.0, 2.1, 1.1), "b": (1.0, 1.0, 1.0, 1.01), "c": (1.0, 3.0, 1.1, 2.9)}.items():
        for flt, v, v2 in (("mip", m, m2), ("gaussian", g, g2)):
            base = {"scene": scene, "roughness": 0.2, "path_motion": "orbit", "filter": flt, "method": "ssct",
                    "mask": "glossy", "noise_floor": 0.5}
            rows += [{**base, "metric": "temporal-relmse", "value": v, "value_second_ref": v2},
                     {**base, "metric": "flicker", "value": v, "value_second_ref": float("nan")}]
    md = temporal_answer_md(pd.DataFrame(rows))
    assert "| a | 0.2 | orbit | 1 | 2 | 0.5 | 0.50x | 0.52x | 0.33x | Gaussian |" in md
    assert "| c | 0.2 | orbit | 3 | 1 | 0.5 | 3.00x | 2.64x | 5.00x | MIP |" in md
    assert "| 0.2 | 1.00x | 1.00x | 3 | 1 / 1 / 0 / 1 |" in md


def test_the_temporal_answer_sets_every_method_against_mip():
    import pandas as pd

    from ssct_drjit.report.temporal import temporal_answer_md
    rows = []
    for scene, vals in {"a": {"mip": 3.0, "gaussian": 2.0, "cov": 1.5}, "b": {"mip": 5.0, "gaussian": 3.0, "cov": 2.0}}.items():
        for name, v in vals.items():
            base = {"scene": scene, "roughness": 0.1, "path_motion": "orbit", "mask": "glossy", "noise_floor": 1.0,
                    "method": "ssct-coverage" if name == "cov" else "ssct", "filter": "mip" if name == "cov" else name}
            rows += [{**base, "metric": "temporal-relmse", "value": v}, {**base, "metric": "flicker", "value": 2 * v}]
    md = temporal_answer_md(pd.DataFrame(rows))
    # above the floor: gaussian (1/2, 2/4) -> 0.50x, coverage (0.5/2, 1/4) -> 0.25x; flicker 0.63x, 0.45x
    assert "| 0.1 | temporal error above the floor | 0.50x | 0.25x |" in md
    assert "| 0.1 | flicker | 0.63x | 0.45x |" in md
    assert "| alpha | quantity | gaussian | coverage (mip) |" in md
