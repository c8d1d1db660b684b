"""Scenarios: determinism, immutability, families, seed splits and bad arguments."""

import numpy as np
import pytest

from marl_restore.grid import load_feeder
from marl_restore.hazards import FAMILIES, SPLITS, sample_scenario, split_seeds


@pytest.fixture(scope="module")
def f13():
    return load_feeder("ieee13")


@pytest.mark.parametrize("family", list(FAMILIES))
def test_same_seed_same_scenario(f13, family):
    a = sample_scenario(f13, family, 11)
    b = sample_scenario(f13, family, 11)
    assert a == b and a.fingerprint() == b.fingerprint()
    c = sample_scenario(f13, family, 12)
    assert c != a and c.fingerprint() != a.fingerprint()


def test_no_global_rng_touched(f13):
    state = np.random.get_state()[1].copy()
    sample_scenario(f13, "combined", 5)
    assert np.array_equal(np.random.get_state()[1], state)


def test_immutable(f13):
    s = sample_scenario(f13, "hurricane", 3)
    with pytest.raises(ValueError):
        s.damaged[0] = True
    with pytest.raises(AttributeError):
        s.seed = 4  # frozen dataclass


def test_contents_consistent():
    f = load_feeder("ieee123")
    for fam in FAMILIES:
        s = sample_scenario(f, fam, 21)
        n = f.components.n
        assert s.damaged.shape == s.confirm_h.shape == s.repair_h.shape == (n,)
        d = s.damaged
        assert np.all(np.isinf(s.confirm_h[~d])) and np.all(np.isfinite(s.confirm_h[d]))
        assert np.all(np.isnan(s.repair_h[~d])) and np.all((s.repair_h[d] > 0) & (s.repair_h[d] <= s.shift_h))
        assert np.all((s.p_damage >= 0) & (s.p_damage <= 1))
        assert len(s.initial_known) + len(s.tickets()) == s.n_damaged
        times = [t for t, _ in s.tickets()]
        assert times == sorted(times) and all(0 < t <= s.horizon_h for t in times)
        closed = s.road_closed
        assert np.all(s.road_reopen_h[closed] > s.road_close_h[closed])
        assert np.all(s.road_reopen_h[~closed] == 0)
        assert len(s.load_multiplier) >= s.horizon_h and np.all(s.load_multiplier > 0.4)
        assert np.all(s.repair_estimate_h > 0)
        if FAMILIES[fam].wind:
            assert s.hazard.category in FAMILIES[fam].categories and s.gust_mps.max() > 0
        else:
            assert np.all(s.gust_mps == 0)
        if not FAMILIES[fam].flood:
            assert np.all(s.depth_m == 0)


def test_family_damage_ordering():
    """Shifted storms (Cat 5, heavy) damage more than Cat 2-4 hurricanes on average."""
    f = load_feeder("ieee13")
    mean = {fam: np.mean([sample_scenario(f, fam, k).n_damaged for k in range(40)]) for fam in ("hurricane", "shifted")}
    assert mean["shifted"] > mean["hurricane"]


def test_splits_disjoint_and_documented():
    ranges = sorted(SPLITS.values())
    for (a0, a1), (b0, b1) in zip(ranges, ranges[1:]):
        assert a1 <= b0
    assert split_seeds("test", 3).tolist() == [2_000_000, 2_000_001, 2_000_002]
    with pytest.raises(ValueError, match="unknown split"):
        split_seeds("dev", 3)
    with pytest.raises(ValueError, match="holds"):
        split_seeds("validation", 20_000)


def test_bad_arguments(f13):
    with pytest.raises(ValueError, match="unknown scenario family 'tornado'"):
        sample_scenario(f13, "tornado", 0)
    with pytest.raises(ValueError, match="seed"):
        sample_scenario(f13, "flood", -1)
    with pytest.raises(ValueError, match="shift_h"):
        sample_scenario(f13, "flood", 1, shift_h=0)
