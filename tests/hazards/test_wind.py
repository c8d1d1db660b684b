import numpy as np
import pytest

from marl_restore.hazards.wind import (
    GUST_FACTOR,
    StormTrack,
    holland_b_h08,
    holland_wind_mps,
    peak_site_wind_mps,
    site_wind_timeseries_mps,
    vmax_h08_mps,
    vw08_rm_median_km,
    vw08_sigma_ln_rm,
)


def test_gust_factor_turns_the_peak_sustained_wind_into_the_scenario_gust():
    """A scenario's gust is 1.3 (NOAA HRD: 3-s gust over 1-min sustained) x land factor x peak sustained wind."""
    from marl_restore.grid import load_feeder
    from marl_restore.hazards import sample_scenario
    from marl_restore.hazards.scenario import WIND_TIMES_H

    assert GUST_FACTOR == 1.3
    f = load_feeder("ieee13")
    for family, seed in (("hurricane", 3), ("shifted", 4)):
        s = sample_scenario(f, family, seed)
        hz = s.hazard
        v = peak_site_wind_mps(f.components.xy_km, hz.track, hz.dp_hpa, hz.rm_km, hz.b, WIND_TIMES_H)
        assert v.max() > 20.0  # a real storm over the feeder
        np.testing.assert_allclose(s.gust_mps, 1.3 * hz.land_factor * v, rtol=1e-12)
        np.testing.assert_allclose(hz.peak_gust_mps(f.components.xy_km), s.gust_mps, rtol=1e-12)


def test_holland_hand_value():
    # r = 80, Rm = 40, B = 1.3, dp = 58 hPa = 5800 Pa, rho = 1.15:
    # x = 0.5**1.3 = 0.406126, exp(-x) = 0.666226,
    # V = sqrt(1.3 * 5800 / 1.15 * 0.406126 * 0.666226) = 42.1190 m/s
    assert holland_wind_mps(80.0, 58.0, 40.0, 1.3) == pytest.approx(42.1190, rel=1e-5)
    assert holland_wind_mps(80.0, 58.0, 40.0, 1.3, v_bg_mps=2.5) == pytest.approx(44.6190, rel=1e-5)


def test_holland_zero_radius_and_vectorised():
    v = holland_wind_mps(np.array([0.0, 10.0, 40.0, 500.0]), 58.0, 40.0, 1.3, v_bg_mps=1.0)
    assert v.shape == (4,)
    assert v[0] == 1.0
    assert np.all(np.isfinite(v))


def test_holland_maximum_at_rm():
    r = np.linspace(1.0, 200.0, 199_001)  # step 0.001 km
    v = holland_wind_mps(r, 58.0, 40.0, 1.3436)
    assert r[np.argmax(v)] == pytest.approx(40.0, abs=2e-3)
    # analytic maximum sqrt(B dp / (rho e)) equals the H08 V_max with dp in hPa
    assert v.max() == pytest.approx(vmax_h08_mps(58.0, 1.3436), rel=1e-9)


def test_holland_validation():
    with pytest.raises(ValueError, match="rm_km"):
        holland_wind_mps(10.0, 58.0, 0.0, 1.3)
    with pytest.raises(ValueError, match="b"):
        holland_wind_mps(10.0, 58.0, 40.0, -1.0)
    with pytest.raises(ValueError, match="r_km"):
        holland_wind_mps(-1.0, 58.0, 40.0, 1.3)


def test_holland_b_h08_hand_value():
    # x = 0.6 (1 - 58/215) = 0.438140, 5**x = 2.024167
    # B_s = -4.4e-5*58**2 + 0.58 - 0.014*28 + 0.15*2.024167 + 1 = 1.343609 (table: ~1.35)
    assert holland_b_h08(58.0, 28.0, 5.0) == pytest.approx(1.343609, rel=1e-6)
    assert holland_b_h08(58.0, -28.0, 5.0) == pytest.approx(1.343609, rel=1e-6)
    assert holland_b_h08(58.0, 28.0, 5.0, 1.0) == pytest.approx(1.373609, rel=1e-6)


def test_vmax_h08_hand_value():
    # sqrt(100 * 1.35 * 58 / (1.15 e)) = 50.0478 m/s (Cat 3 table: 50 m/s)
    assert vmax_h08_mps(58.0, 1.35) == pytest.approx(50.0478, rel=1e-5)


def test_vw08_rm_and_sigma():
    # exp(3.015 - 6.291e-5 * 58**2 + 0.0337 * 28) = 42.392 km (table: 42)
    assert vw08_rm_median_km(58.0, 28.0) == pytest.approx(42.3925, rel=1e-5)
    s = vw08_sigma_ln_rm(np.array([50.0, 87.0, 100.0, 120.0, 130.0]))
    np.testing.assert_allclose(s, [0.448, 0.448, 1.137 - 0.792, 1.137 - 0.9504, 0.186])


def test_storm_track_position():
    tr = StormTrack(10.0, -5.0, 90.0, 10.0)  # north at 36 km/h
    p = tr.position_km(np.array([0.0, 1.0, 2.0]))
    assert p.shape == (3, 2)
    np.testing.assert_allclose(p, [[10, -5], [10, 31], [10, 67]], atol=1e-9)
    assert tr.position_km(0.5).shape == (2,)
    with pytest.raises(ValueError, match="speed_mps"):
        StormTrack(0, 0, 0, -1.0)


def test_peak_on_track_equals_holland_max():
    tr = StormTrack(0.0, 0.0, 0.0, 5.0)  # east at 18 km/h
    t = np.arange(0.0, 40.0, 0.01)
    peak = peak_site_wind_mps(np.array([[300.0, 0.0]]), tr, 58.0, 40.0, 1.3436, t)
    assert peak.shape == (1,)
    assert peak[0] == pytest.approx(vmax_h08_mps(58.0, 1.3436), rel=0.01)


def test_peak_left_right():
    tr = StormTrack(0.0, 0.0, 0.0, 5.0)
    t = np.arange(0.0, 40.0, 0.05)
    xy = np.array([[300.0, 30.0], [300.0, -30.0]])  # left (north), right (south)
    sym = peak_site_wind_mps(xy, tr, 58.0, 40.0, 1.3436, t, asymmetry=0.0)
    assert sym[0] == pytest.approx(sym[1], rel=1e-12)
    asym = peak_site_wind_mps(xy, tr, 58.0, 40.0, 1.3436, t, asymmetry=0.5)
    assert asym[1] > sym[1] > asym[0]
    assert asym[1] - asym[0] <= 2 * 0.5 * 5.0 + 1e-9


def test_site_wind_timeseries_shape_and_clip():
    tr = StormTrack(0.0, 0.0, 0.0, 10.0)
    t = np.linspace(0.0, 10.0, 11)
    xy = np.array([[0.0, 500.0], [0.0, -500.0], [50.0, 0.0]])
    v = site_wind_timeseries_mps(xy, tr, 1.0, 40.0, 1.3, t, asymmetry=1.0)
    assert v.shape == (3, 11)
    assert np.all(v >= 0)
    assert np.all(v[0] == 0.0)  # far left of a weak storm: negative V_bg clipped
