"""Noise generators respect ||eps|| <= b and ||eps'|| <= v_b (Assumption 1), and the bound-reaching ones reach them."""

import numpy as np
import pytest

from sim_agents.noise import NOISE_MODELS, AdversarialNoise, RandomWalkNoise, RotatingNoise, make_noise
from utm.errors import DomainError

H = 0.01


def _path(gen, steps, toward=None, margin=None):
    out = [gen.start()]
    for k in range(steps):
        m = None if margin is None else margin(k)
        out.append(gen.advance(H, toward, m))
    return np.stack(out)  # (steps + 1, n, 3)


def _check_bounds(path, b, v_b):
    radius = np.linalg.norm(path, axis=2)
    rate = np.linalg.norm(np.diff(path, axis=0), axis=2) / H
    assert np.all(radius <= b * (1 + 1e-12) + 1e-15)
    assert np.all(rate <= v_b * (1 + 1e-9) + 1e-12)
    return radius, rate


@pytest.fixture
def bounds():
    rng = np.random.default_rng(0)
    n = 40
    return rng.uniform(0.5, 5.0, n), rng.uniform(0.2, 6.0, n)


@pytest.mark.parametrize("model", sorted(NOISE_MODELS))
def test_every_generator_respects_both_bounds(model, bounds):
    b, v_b = bounds
    n = b.size
    gen = make_noise(model, b, v_b, np.random.default_rng(1))
    toward = np.random.default_rng(2).normal(size=(n, 3))
    toward /= np.linalg.norm(toward, axis=1, keepdims=True)
    _check_bounds(_path(gen, 3000, toward, lambda k: np.where((k // 300) % 2 == 0, 50.0, -1.0)), b, v_b)


def test_zero_noise_is_zero(bounds):
    b, v_b = bounds
    path = _path(make_noise("zero", b, v_b, np.random.default_rng(0)), 100)
    assert not path.any()


def test_rotating_noise_sits_on_both_bounds(bounds):
    b, v_b = bounds
    radius, rate = _check_bounds(_path(RotatingNoise(b, v_b, np.random.default_rng(3)), 2000), b, v_b)
    np.testing.assert_allclose(radius, np.broadcast_to(b, radius.shape), rtol=1e-12)
    # Chord rate = v_b sinc(w h / 2): within (w h)^2 / 24 of v_b.
    np.testing.assert_allclose(rate, np.broadcast_to(v_b, rate.shape), rtol=((v_b / b).max() * H) ** 2 / 24 + 1e-12)


def test_rotating_horizontal_stays_horizontal():
    path = _path(RotatingNoise([2.0], [1.0], np.random.default_rng(0), horizontal=True), 500)
    assert np.all(path[..., 2] == 0)


def test_random_walk_reaches_the_position_bound_and_moves_at_v_b():
    rng = np.random.default_rng(5)
    b, v_b = rng.uniform(0.5, 3.0, 20), rng.uniform(1.0, 3.0, 20)
    radius, rate = _check_bounds(_path(RandomWalkNoise(b, v_b, np.random.default_rng(4)), 5000), b, v_b)
    # Each walk reaches 98 % of its ball within 50 s (persistence time b / v_b <= 3 s here) ...
    assert np.all(radius.max(axis=0) >= 0.98 * b)
    # ... and moves at exactly v_b except on the steps where it reflects.
    assert np.mean(np.isclose(rate, v_b, rtol=1e-9)) > 0.95


def test_adversarial_toward_reaches_b_at_rate_v_b():
    b, v_b = np.array([2.0, 5.0]), np.array([1.0, 6.0])
    toward = np.array([[1.0, 0, 0], [0, 0, 1.0]])
    path = _path(AdversarialNoise(b, v_b, np.random.default_rng(0), mode="toward"), 400, toward)
    radius, rate = _check_bounds(path, b, v_b)
    np.testing.assert_allclose(radius[-1], b)
    np.testing.assert_allclose(path[-1], toward * b[:, None])
    np.testing.assert_allclose(rate[:50], np.broadcast_to(v_b, (50, 2)))  # full speed until the bound


def test_adversarial_swing_spends_its_whole_range_when_the_margin_drops():
    b, v_b = np.array([3.0]), np.array([3.0])
    toward = np.array([[0, 1.0, 0]])
    gen = AdversarialNoise(b, v_b, np.random.default_rng(0), mode="swing", trigger=2.0)
    path = _path(gen, 600, toward, lambda k: np.array([10.0 if k < 300 else 0.0]))
    _check_bounds(path, b, v_b)
    np.testing.assert_allclose(path[300, 0], [0, -3.0, 0])  # charged to the far bound while clear
    np.testing.assert_allclose(path[-1, 0], [0, 3.0, 0])  # swung through 2 b
    # 2 b = 6 m at 3 m/s takes 2 s = 200 steps.
    np.testing.assert_allclose(path[500, 0], [0, 3.0, 0], atol=1e-9)


def test_away_is_the_mirror_of_toward():
    toward = np.array([[0.6, 0.8, 0]])
    a = _path(AdversarialNoise([1.0], [0.5], np.random.default_rng(0), mode="toward"), 300, toward)
    b = _path(AdversarialNoise([1.0], [0.5], np.random.default_rng(0), mode="away"), 300, toward)
    np.testing.assert_allclose(a, -b)


@pytest.mark.parametrize("model", ["random_walk", "rotating"])
def test_seeded_and_reproducible(model, bounds):
    b, v_b = bounds
    one = _path(make_noise(model, b, v_b, np.random.default_rng(42)), 300)
    two = _path(make_noise(model, b, v_b, np.random.default_rng(42)), 300)
    other = _path(make_noise(model, b, v_b, np.random.default_rng(43)), 300)
    assert one.tobytes() == two.tobytes()
    assert not np.array_equal(one, other)


def test_bad_inputs_are_refused():
    rng = np.random.default_rng(0)
    with pytest.raises(DomainError, match="b"):
        make_noise("rotating", [-1.0], [1.0], rng)
    with pytest.raises(DomainError, match="unknown noise model"):
        make_noise("gaussian", [1.0], [1.0], rng)
    with pytest.raises(DomainError, match="bad options"):
        make_noise("rotating", [1.0], [1.0], rng, mode="swing")
    with pytest.raises(DomainError, match="mode"):
        make_noise("adversarial", [1.0], [1.0], rng, mode="sideways")
    with pytest.raises(DomainError, match="v_b"):
        make_noise("zero", [1.0, 2.0], [1.0], rng)
    with pytest.raises(DomainError, match="toward"):
        make_noise("adversarial", [1.0], [1.0], rng).advance(H)
