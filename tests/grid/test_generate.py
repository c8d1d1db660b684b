"""Procedural feeders: deterministic per seed, radial with ties, protected, loadable, and an
episode runs on them."""

import numpy as np
import pytest

from marl_restore.envs import EnvConfig, env as make_env
from marl_restore.grid import load_feeder
from marl_restore.grid.loader import FeederWarning
from marl_restore.grid.generate import generate_feeder
from marl_restore.policies import make_policy, run_episode
from marl_restore.sim import SimConfig


def _files(folder):
    return {p.name: p.read_text() for p in sorted(folder.iterdir())}


def test_the_same_seed_writes_the_same_files(tmp_path):
    a = _files(generate_feeder(tmp_path / "a", 7))
    b = _files(generate_feeder(tmp_path / "b", 7))
    c = _files(generate_feeder(tmp_path / "c", 8))
    assert a == b and a != c
    assert set(a) == {"buses.csv", "branches.csv", "lines.csv", "loads.csv", "critical_loads.csv", "protection.csv",
                      "depots.csv", "settings.csv"}


@pytest.mark.parametrize("seed", range(8))
def test_generated_feeders_are_radial_protected_and_tied(tmp_path, seed):
    f = load_feeder(generate_feeder(tmp_path / f"g{seed}", seed))
    t = f.topology
    n_ties = int((~t.normal_switch_closed).sum())
    assert 1 <= n_ties <= 2
    assert f.n_branches - n_ties == f.n_buses - 1  # a tree when the ties are open
    reached = t.reach(t.normal_switch_closed)[0]
    assert reached.all() and t.is_radial(t.normal_switch_closed)
    kinds = set(t.device_kind)
    assert {"breaker", "fuse", "switch"} <= kinds
    assert 1 <= int(t.load_critical.sum()) <= 3
    kw = t.load_kw
    assert kw.min() >= 10 and kw.max() <= 400
    # every line's length is the distance between its buses (km, the territory's scale)
    assert 3.0 <= f.settings.territory_across_km <= 20.0


def test_switch_spacing_sets_the_number_of_trunk_switches(tmp_path):
    """About one sectionalizing switch per ``switch_spacing_km`` of trunk (at most one per trunk bus);
    the default spacing of 2 km writes the same files as not passing it."""
    default = generate_feeder(tmp_path / "d", 4, trunk_km=6.0, n_laterals=8, n_ties=1)
    same = generate_feeder(tmp_path / "s", 4, trunk_km=6.0, n_laterals=8, n_ties=1, switch_spacing_km=2.0)
    assert _files(default) == _files(same)
    dense = generate_feeder(tmp_path / "x", 4, trunk_km=6.0, n_laterals=8, n_ties=1, switch_spacing_km=0.5)
    for folder, want in ((default, 3), (dense, 12)):  # round(6 / 2) and round(6 / 0.5) sectionalizers
        t = load_feeder(folder).topology
        n_trunk_buses = sum(1 for line in (folder / "buses.csv").read_text().splitlines()[1:]
                            if line.startswith("T") and not line.split(",")[0].endswith("s"))
        n_sect = int(t.normal_switch_closed.sum())
        assert n_sect == min(want, n_trunk_buses - 1)
        assert int((~t.normal_switch_closed).sum()) == 1  # the one tie
        assert t.is_radial(t.normal_switch_closed) and t.reach(t.normal_switch_closed)[0].all()


def test_regulators_bring_a_long_trunk_within_limits(tmp_path):
    """A 12 km trunk with 30 laterals (9.8 MW) sags to 0.80 pu intact; with ``regulators`` each
    regulator sits where the trunk would fall below 0.98 pu, its tap the smallest 5/8 % step that
    lifts its output to 1.03 pu, and the intact feeder is within the default limits."""
    from marl_restore.grid.generate import REGULATOR_RULE
    from marl_restore.grid.powerflow import DEFAULT_LIMITS, lindistflow

    kw = dict(trunk_km=12.0, n_laterals=30, n_ties=2)
    with pytest.warns(FeederWarning, match="violates the default power-flow limits"):
        plain = load_feeder(generate_feeder(tmp_path / "p", 5, **kw))
    assert np.nanmin(lindistflow(plain).v_pu) < 0.85
    assert not (tmp_path / "p" / "regulators.csv").exists()
    folder = generate_feeder(tmp_path / "r", 5, regulators=True, **kw)
    f = load_feeder(folder)
    res = lindistflow(f)
    assert not res.violations(DEFAULT_LIMITS)
    regs = [line.split(",") for line in (folder / "regulators.csv").read_text().splitlines()[1:]]
    ends = {r[0]: (r[2], r[3]) for r in (line.split(",") for line in
                                          (folder / "transformers.csv").read_text().splitlines()[1:])}
    assert 1 <= len(regs) <= REGULATOR_RULE["max_count"]
    step = REGULATOR_RULE["tap_step"]
    for _, xf, tap in regs:
        tap = float(tap)
        v_in, v_out = (res.v_pu[f.bus_index[b]] for b in ends[xf])
        n_steps = round((tap - 1.0) / step)
        assert abs(tap - (1.0 + n_steps * step)) < 1e-9 and tap <= REGULATOR_RULE["max_tap"]
        assert v_out == pytest.approx(tap * v_in, abs=1e-3)  # a near-ideal regulator
        # placed where its input was still above the trigger; its output near the set point (the
        # regulators below it move both by a few thousandths after its tap was chosen)
        assert v_in >= REGULATOR_RULE["trigger_pu"] - 0.01
        assert REGULATOR_RULE["set_pu"] - 0.01 <= v_out <= REGULATOR_RULE["set_pu"] + step + 0.01
    # the loads and everything but the regulators are those of the plain feeder
    assert (folder / "loads.csv").read_text() == (tmp_path / "p" / "loads.csv").read_text()
    assert f.n_buses == plain.n_buses + len(regs)


def test_bad_arguments_fail_with_one_line(tmp_path):
    for kw, msg in (({"seed": -1}, "seed = -1"), ({"seed": 1, "trunk_km": 0.1}, "trunk_km = 0.1"),
                    ({"seed": 1, "n_laterals": 99}, "n_laterals = 99"),
                    ({"seed": 1, "switch_spacing_km": 0.0}, "switch_spacing_km = 0.0")):
        with pytest.raises(ValueError, match=msg) as ei:
            generate_feeder(tmp_path / "x", **kw)
        assert "\n" not in str(ei.value)


def test_an_episode_runs_on_a_generated_feeder_and_decisions_matter(tmp_path):
    """Three hurricanes on a generated feeder with 4 crews: every episode ends (done, or the
    horizon), and greedy-value's total ENS is below random's."""
    folder = generate_feeder(tmp_path / "g", 3)
    e = make_env(config=EnvConfig(feeder=str(folder), sim=SimConfig(n_crews=4)))
    total = {}
    for pol in ("greedy-value", "random"):
        total[pol] = 0.0
        for seed in range(3):
            m = run_episode(e, make_policy(pol), options={"scenario_seed": seed, "family": "hurricane"}, seed=seed)
            assert m["terminated"] or m["truncated"]
            total[pol] += m["ens_mwh"]
    assert 0 < total["greedy-value"] < total["random"]
