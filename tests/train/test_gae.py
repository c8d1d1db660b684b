import numpy as np
import pytest

from marl_restore.train.gae import compute_gae


def test_hand_computed_semi_mdp_with_terminal_in_the_middle():
    # gamma = 0.9 per hour, lambda = 0.8; decision 1 ends an episode (done), dt != 1.
    r = [1.0, 2.0, 3.0, 4.0]
    v = [0.5, 1.0, 1.5, 2.0]
    d = [0, 1, 0, 0]
    dt = [2.0, 1.0, 0.5, 1.0]
    adv, ret = compute_gae(r, v, d, dt, last_value=3.0, gamma=0.9, lam=0.8)
    # t=3: disc 0.9^1 = 0.9;  delta = 4 + 0.9*3 - 2 = 4.7;  A3 = 4.7
    # t=2: disc 0.9^0.5 = 0.9486833; delta = 3 + 0.9486833*2.0 - 1.5 = 3.3973666
    #      A2 = 3.3973666 + 0.9486833*0.8*4.7 = 3.3973666 + 3.5670492 = 6.9644158
    # t=1: done -> no bootstrap, no carry:  delta = 2 - 1 = 1;  A1 = 1
    # t=0: disc 0.9^2 = 0.81; delta = 1 + 0.81*1.0 - 0.5 = 1.31;  A0 = 1.31 + 0.81*0.8*1 = 1.958
    np.testing.assert_allclose(adv, [1.958, 1.0, 6.9644158, 4.7], atol=1e-6)
    # returns = A + V
    np.testing.assert_allclose(ret, [2.458, 2.0, 8.4644158, 6.7], atol=1e-6)


def test_gamma_lambda_one_is_reward_to_go_minus_value():
    r, v = np.array([1.0, -2.0, 0.5]), np.array([0.3, 0.1, -0.2])
    adv, ret = compute_gae(r, v, [0, 0, 1], [3.0, 7.0, 1.0], last_value=99.0, gamma=1.0, lam=1.0)
    # terminal at the end: last_value ignored; returns are the reward-to-go 1-2+0.5, -2+0.5, 0.5
    np.testing.assert_allclose(ret, [-0.5, -1.5, 0.5])
    np.testing.assert_allclose(adv, ret - v)


def test_zero_dt_means_no_discount():
    adv, _ = compute_gae([0.0], [0.0], [0], [0.0], last_value=2.0, gamma=0.5, lam=0.9)
    assert adv[0] == pytest.approx(2.0)  # 0.5 ** 0 = 1


def test_shape_mismatch_and_negative_dt_are_refused():
    with pytest.raises(ValueError, match="same"):
        compute_gae([1.0, 2.0], [0.0], [0, 0], [1.0, 1.0], 0.0, 0.9, 0.9)
    with pytest.raises(ValueError, match="dt_h"):
        compute_gae([1.0], [0.0], [0], [-1.0], 0.0, 0.9, 0.9)
