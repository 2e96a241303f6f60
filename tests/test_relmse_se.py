"""relmse_se: the delta-method standard error of relMSE from the reference's noise, against the
spread of relMSE over many re-drawn references (fixed seeds)."""
import numpy as np

from ssct_drjit.measure.metrics import relmse, relmse_se


def _frame(seed=0, shape=(24, 32, 3)):
    rng = np.random.default_rng(seed)
    truth = rng.uniform(0.05, 2.0, shape)
    a = truth * rng.uniform(0.7, 1.3, shape)          # two test images, different errors
    b = truth * rng.uniform(0.8, 1.2, shape)
    var = (0.03 * truth) ** 2 * rng.uniform(0.5, 2.0, shape)
    return rng, truth, a, b, var


def _spread(rng, truth, var, images, n=600):
    vals = []
    for _ in range(n):
        r = np.maximum(truth + rng.standard_normal(truth.shape) * np.sqrt(var), 0.0)
        vals.append([relmse(im, r)[0] for im in images])
    return np.asarray(vals)


def test_relmse_se_matches_the_spread_over_redrawn_references():
    rng, truth, a, b, var = _frame()
    mask = np.zeros(truth.shape[:2], bool)
    mask[4:20, 3:29] = True
    vals = _spread(rng, truth, var, [a])
    se = relmse_se(a, truth, var)
    # 600 draws: the sample SD is within ~6% (2 sigma) of the true one; first order adds a little
    assert abs(vals[:, 0].std(ddof=1) / se - 1) < 0.12
    assert relmse_se(a, truth, var, mask) > se        # fewer pixels, larger error
    assert np.isnan(relmse_se(a, truth, var, np.zeros_like(mask)))


def test_the_sum_of_two_se_bounds_their_difference_spread():
    rng, truth, a, b, var = _frame(seed=1)
    vals = _spread(rng, truth, var, [a, b])
    diff_sd = (vals[:, 0] - vals[:, 1]).std(ddof=1)
    bound = relmse_se(a, truth, var) + relmse_se(b, truth, var)
    assert diff_sd < bound
    assert relmse_se(a, truth, np.zeros_like(var)) == 0.0


def test_the_relmse_metric_row_carries_it():
    from ssct_drjit.measure.metrics import evaluate
    _, truth, a, _, var = _frame(seed=2)
    rows = {r.metric: r for r in evaluate(a, truth, metrics=["relmse", "rmse"], variance=var)}
    assert rows["relmse"].se == relmse_se(a, truth, var)
    assert rows["rmse"].se is None
