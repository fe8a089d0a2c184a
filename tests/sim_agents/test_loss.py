"""Loss models: Bernoulli draws as before, Gilbert-Elliott against utm.core's exact run probability."""

import numpy as np
import pytest

from sim_agents.loss import BernoulliLoss, GilbertElliottLoss
from utm.core import run_probability_gilbert_elliott, run_probability_iid
from utm.errors import DomainError

GE = {"p_gb": 0.05, "p_bg": 0.3, "loss_good": 0.02, "loss_bad": 0.8}
M, N = 4000, 100  # broadcasters (independent samples), packets each


def _fly(model, steps, seed):
    """``steps`` draws for every broadcaster: (steps, n) lost masks."""
    rng = np.random.default_rng(seed)
    idx = np.arange(model.n)
    return np.array([model.draw(idx, rng) for _ in range(steps)])


def _run_max(lost):
    run = np.zeros(lost.shape[1], dtype=np.int64)
    best = run.copy()
    for row in lost:
        run = np.where(row, run + 1, 0)
        np.maximum(best, run, out=best)
    return best


def test_bernoulli_is_one_uniform_draw_per_packet_as_the_link_always_drew():
    theta = np.array([0.1, 0.5, 0.0, 1.0])
    idx = np.array([0, 1, 3])
    got = BernoulliLoss(theta).draw(idx, np.random.default_rng(7))
    np.testing.assert_array_equal(got, np.random.default_rng(7).random(3) < theta[idx])
    assert BernoulliLoss(theta).mean_loss is not None
    np.testing.assert_array_equal(BernoulliLoss(theta).worst_loss, theta)


def test_gilbert_elliott_long_run_loss_rate():
    model = GilbertElliottLoss(*(np.full(M, GE[k]) for k in ("p_gb", "p_bg", "loss_good", "loss_bad")))
    lost = _fly(model, N, seed=1)
    per_broadcaster = lost.sum(axis=0)  # independent across broadcasters, bursty within
    se = per_broadcaster.std(ddof=1) / np.sqrt(M) / N
    mean = float(model.mean_loss[0])
    assert mean == pytest.approx((0.05 * 0.8 + 0.3 * 0.02) / 0.35)
    assert abs(per_broadcaster.mean() / N - mean) < 5 * se
    # The first packet already sees the stationary channel.
    assert abs(lost[0].mean() - mean) < 5 * np.sqrt(mean * (1 - mean) / M)


@pytest.mark.parametrize("n", [0, 1, 2, 3, 5, 8])
def test_gilbert_elliott_run_lengths_match_the_exact_probability(n):
    model = GilbertElliottLoss(*(np.full(M, GE[k]) for k in ("p_gb", "p_bg", "loss_good", "loss_bad")))
    runs = _run_max(_fly(model, N, seed=2 + n))
    p = run_probability_gilbert_elliott(GE["p_gb"], GE["p_bg"], GE["loss_good"], GE["loss_bad"], N, n)
    observed = float(np.mean(runs > n))
    tol = 5 * np.sqrt(p * (1 - p) / M) + 1 / M  # binomial standard error of M independent broadcasters
    assert abs(observed - p) < tol
    # The same mean loss i.i.d. would be refuted for the longer runs: bursts matter.
    if n >= 3:
        assert abs(observed - run_probability_iid(float(model.mean_loss[0]), N, n)) > tol


def test_gilbert_elliott_worst_loss_bounds_every_run():
    model = GilbertElliottLoss([0.1], [0.2], [0.3], [0.6])
    np.testing.assert_array_equal(model.worst_loss, [0.6])


def test_state_is_per_broadcaster():
    # A channel stuck bad (p_bg = 0, loss_bad = 1) once bad loses everything; a stuck good one nothing.
    model = GilbertElliottLoss([1.0, 0.0], [0.0, 1.0], [0.0, 0.0], [1.0, 1.0])
    lost = _fly(model, 50, seed=3)
    assert lost[:, 0].all() and not lost[:, 1].any()


@pytest.mark.parametrize(
    ("args", "field"),
    [
        (([1.5], [0.1], [0.0], [1.0]), "p_gb"),
        (([0.1], [-0.1], [0.0], [1.0]), "p_bg"),
        (([0.1], [0.1], [np.nan], [1.0]), "loss_good"),
        (([0.1], [0.1], [0.0], [1.0, 1.0]), "loss_bad"),
        (([0.0], [0.0], [0.0], [1.0]), "p_bg"),
    ],
)
def test_bad_parameters_are_refused(args, field):
    with pytest.raises(DomainError) as err:
        GilbertElliottLoss(*args)
    assert err.value.field == field


def test_bad_theta_is_refused():
    with pytest.raises(DomainError) as err:
        BernoulliLoss([1.2])
    assert err.value.field == "theta"
