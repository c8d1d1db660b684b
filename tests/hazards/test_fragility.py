import numpy as np
import pytest

from marl_restore.hazards.fragility import lognormal_fragility, union_probability


def test_median_and_one_beta():
    assert lognormal_fragility(60.0, 60.0, 0.2) == pytest.approx(0.5)
    assert lognormal_fragility(60.0 * np.exp(0.2), 60.0, 0.2) == pytest.approx(0.8413447, rel=1e-6)


def test_hand_value_pole():
    # ln(50/60) / 0.2 = -0.911608, Phi = 0.180988
    assert lognormal_fragility(50.0, 60.0, 0.2) == pytest.approx(0.180988, rel=1e-5)


def test_edge_cases():
    p = lognormal_fragility(np.array([0.0, -1.0, 30.0, np.inf]), 60.0, 0.2)
    np.testing.assert_allclose(p[:2], 0.0)
    assert p[3] == 1.0
    assert lognormal_fragility(100.0, np.inf, 0.2) == 0.0
    assert lognormal_fragility(np.inf, np.inf, 0.2) == 0.0


def test_broadcasting():
    p = lognormal_fragility(np.array([[30.0], [60.0], [90.0]]), np.array([60.0, 90.0]), 0.3)
    assert p.shape == (3, 2)
    assert p[1, 0] == pytest.approx(0.5) and p[2, 1] == pytest.approx(0.5)


def test_validation():
    with pytest.raises(ValueError, match="beta"):
        lognormal_fragility(1.0, 1.0, 0.0)
    with pytest.raises(ValueError, match="x50"):
        lognormal_fragility(1.0, -1.0, 0.3)


def test_union_hand_value_and_bound():
    assert union_probability(0.2, 0.5) == pytest.approx(0.6)
    rng = np.random.default_rng(0)
    a, b, c = rng.random((3, 100))
    u = union_probability(a, b, c)
    assert np.all(u >= np.maximum(np.maximum(a, b), c) - 1e-15)
    assert np.all(u <= 1.0)
    np.testing.assert_allclose(union_probability(a), a)


def test_union_validation():
    with pytest.raises(ValueError):
        union_probability()
    with pytest.raises(ValueError, match=r"p\[1\]"):
        union_probability(0.2, 1.5)
