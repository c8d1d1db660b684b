"""The ``paper`` preset on the published protection is the 0.2 simulator, decision for decision.

``data/paper_0_2.{npz,json}`` hold nine scenarios sampled by marl_restore 0.2 (six ieee13 K=6,
three ieee123 K=12) and what the 0.2 simulator did with a seeded mask-following random policy on
them: the SHA-1 of every (time, crew, decision meaning) and the episode metrics. The same policy
on the same scenarios must give the same decisions and the same metrics here.
"""

from __future__ import annotations

import hashlib
import json
from pathlib import Path

import numpy as np
import pytest

from marl_restore.grid import load_feeder
from marl_restore.hazards.access import RhoSchedule
from marl_restore.hazards.scenario import HazardParams, Scenario
from marl_restore.sim import SimConfig, Simulator

DATA = Path(__file__).parent / "data"
META = json.loads((DATA / "paper_0_2.json").read_text())


@pytest.mark.parametrize("i", range(len(META)), ids=[f"{m['feeder']}-{m['seed']}" for m in META])
def test_paper_preset_reproduces_0_2(i):
    m = META[i]
    arrays = np.load(DATA / "paper_0_2.npz")
    a = {name: arrays[f"{i}_{name}"] for name in ("gust_mps", "depth_m", "p_damage", "damaged", "confirm_h",
                                                    "repair_h", "repair_estimate_h", "road_closed", "road_close_h",
                                                    "road_reopen_h", "load_multiplier")}
    feeder = load_feeder(m["feeder"], protection="published")
    sc = Scenario(feeder.name, m["family"], m["seed"], HazardParams(), a["gust_mps"], a["depth_m"], a["p_damage"],
                  a["damaged"], a["confirm_h"], a["repair_h"], a["repair_estimate_h"], a["road_closed"],
                  a["road_close_h"], a["road_reopen_h"], RhoSchedule(**m["rho"]), a["load_multiplier"],
                  m["clock_h0"], m["shift_h"], m["horizon_h"])
    sim = Simulator(feeder, SimConfig.preset("paper", n_crews=m["K"]))
    rng = np.random.default_rng(m["seed"])
    sim.reset(sc)
    meanings = []
    while not sim.done:
        for k in sim.due_crews():
            act = int(rng.choice(np.flatnonzero(sim.mask(k))))
            meanings.append((round(sim.t, 9), k, sim.describe(act)))
            sim.apply(k, act)
        sim.advance()
    assert len(meanings) == m["n_decisions"]
    assert hashlib.sha1(json.dumps(meanings).encode()).hexdigest() == m["decisions_sha1"]
    got = sim.metrics.summary()
    for key, v in m["metrics"].items():
        assert got[key] == pytest.approx(v, rel=1e-12, abs=1e-12), key
