"""The balanced models against the unbalanced OpenDSS solution: voltage, loading, served kW, verdicts.

For ieee13, ieee123 and ieee8500, on intact, switched and damaged configurations, prints the
figures of :func:`marl_restore.grid.opendss.compare.compare` for LinDistFlow and pandapower's
balanced AC against OpenDSS (``run_opendss``), then the switching-mask check: for states of
sampled storms, every normally-open switch whose closing the mask would consider, the verdict of
the limits under LinDistFlow against the verdict on every OpenDSS phase.

    taskset -c 0 python benchmarks/bench_opendss.py [--feeders ieee13 ieee123 ieee8500] [--no-ac] [--storms 6]
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace

import numpy as np

from marl_restore.grid import load_feeder
from marl_restore.grid.opendss.compare import balanced_errors, compare, transfer_pairs
from marl_restore.grid.opendss.reference import run_opendss
from marl_restore.grid.powerflow import DEFAULT_LIMITS, lindistflow
from marl_restore.hazards import sample_scenario, split_seeds


def configs(feeder) -> dict[str, dict]:
    """Named configurations: intact, switched (transfers through ties, an opened switch), damaged."""
    f = feeder
    names = list(f.components.names)
    out = {"intact": {}}
    for opened, closed in transfer_pairs(f):
        out[f"{opened} open, {closed} closed"] = dict(switch_closed={opened: False, closed: True})
    # the sectionalizing switch that drops the largest share of load below 60 %
    topo, best = f.topology, None
    for s, name in enumerate(topo.switch_names):
        if not topo.normal_switch_closed[s]:
            continue
        sw = topo.normal_switch_closed.copy()
        sw[s] = False
        share = 1.0 - topo.served_kw(np.zeros(f.components.n, bool), sw) / f.total_load_kw
        if share < 0.6 and (best is None or share > best[1]):
            best = (name, share)
    if best is not None:
        out[f"{best[0]} open ({100 * best[1]:.0f} % of load off)"] = dict(switch_closed={best[0]: False})
    # damage: the first lateral pole, and the damage of a sampled storm
    lateral = next((n for n in names if n.startswith("pole:") and
                    f.branches[f.components.branch[names.index(n)]].n_phases < 3), None)
    if lateral:
        mask = np.zeros(f.components.n, bool)
        mask[names.index(lateral)] = True
        out[f"{lateral} damaged"] = dict(damaged=mask)
    for seed in split_seeds("test", 20):
        sc = sample_scenario(f, "hurricane", int(seed))
        served = topo.served_kw(sc.damaged, topo.normal_switch_closed) / f.total_load_kw
        if 0.2 < served < 0.9:
            out[f"storm {int(seed)} ({sc.n_damaged} damaged, {100 * served:.0f} % served)"] = dict(damaged=sc.damaged)
            break
    return out


def mask_verdicts(feeder, n_storms: int, limits=DEFAULT_LIMITS) -> tuple[int, int, int, int]:
    """``(candidates, agree, ldf_only, dss_only)``: closings feasible under LinDistFlow only or OpenDSS only."""
    topo = feeder.topology
    n = agree = ldf_only = dss_only = 0
    for seed in split_seeds("test", n_storms):
        sc = sample_scenario(feeder, "hurricane", int(seed))
        states = [topo.normal_switch_closed.copy()]
        for opened, _ in transfer_pairs(feeder):
            sw = topo.normal_switch_closed.copy()
            sw[topo.switch_names.index(opened)] = False
            states.append(sw)
        for sw in states:
            for t in np.flatnonzero(~sw):
                if not topo.closing_keeps_radial(sw, int(t)):
                    continue
                trial = sw.copy()
                trial[t] = True
                ldf = lindistflow(feeder, trial, limits=limits, damaged=sc.damaged)
                if ldf.bus_energized.sum() <= 1:
                    continue
                ref = run_opendss(feeder, trial, damaged=sc.damaged)
                a, b = ldf.feasible(limits), ref.feasible(limits)
                n += 1
                agree += a == b
                ldf_only += a and not b
                dss_only += b and not a
    return n, agree, ldf_only, dss_only


def main(argv=None) -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--feeders", nargs="+", default=["ieee13", "ieee123", "ieee8500"])
    p.add_argument("--no-ac", action="store_true", help="skip pandapower (slow to build on ieee8500)")
    p.add_argument("--storms", type=int, default=6, help="storms for the switching-mask verdicts")
    args = p.parse_args(argv)
    cols = ("dv_max", "dv_mean", "dv_mean_phase_max", "v_min_err", "loading_err", "loading_max", "dss_loading_max",
            "served_err")
    print("max/mean |dV| = worst phase against the balanced voltage (pu); dV(mean ph) against the phase mean;")
    print("v_min err = balanced minimum - lowest OpenDSS phase; loading err on branches with >= 10 % of the head flow;")
    print("served err = (balanced - OpenDSS served kW) / OpenDSS; feasible = verdict of the default limits (LDF / OpenDSS)\n")
    head = (f"{'feeder':9s} {'configuration':44s} {'model':11s} {'max|dV|':>8s} {'mean|dV|':>8s} {'dV(mean ph)':>11s} "
            f"{'v_min err':>9s} {'load err':>8s} {'load max':>8s} {'DSS load':>8s} {'served':>7s} {'feasible':>9s} {'dead ph':>7s}")
    print(head)
    for name in args.feeders:
        f = load_feeder(name)
        for label, kw in configs(f).items():
            t0 = time.perf_counter()
            res = compare(f, ac=not args.no_ac, **kw)
            models = ["lindistflow"] + ([] if args.no_ac else ["pandapower"])
            for m in models:
                e = res[m]
                if not e.get("converged", True):
                    print(f"{name:9s} {label[:44]:44s} {m:11s} (did not converge)")
                    continue
                v = [e[c] for c in cols]
                print(f"{name:9s} {label[:44]:44s} {m:11s} {v[0]:8.4f} {v[1]:8.4f} {v[2]:11.4f} {v[3]:+9.4f} "
                      f"{v[4]:8.3f} {v[5]:8.3f} {v[6]:8.3f} {100 * v[7]:+6.1f}% {str(e['feasible'])[0]}/"
                      f"{str(e['dss_feasible'])[0]}     {e['dead_phase_buses']:7d}")
            print(f"{'':9s} {'':44s} {'(opendss':11s} converged {res['opendss'].converged}, "
                  f"losses {res['opendss'].loss_kw:.0f} kW, {time.perf_counter() - t0:.1f} s)")
    print("\nswitching mask: closings of normally-open switches in storm states (LinDistFlow verdict vs OpenDSS phases)")
    for name in args.feeders:
        f = load_feeder(name)
        for label, lim in (("phase check", DEFAULT_LIMITS), ("no phase check", replace(DEFAULT_LIMITS, phase_check=False))):
            n, agree, lo, do = mask_verdicts(f, args.storms, lim)
            print(f"  {name:9s} {label:15s} {n:4d} candidate closings: {agree} agree, {lo} feasible under "
                  f"LinDistFlow only, {do} under OpenDSS only")


if __name__ == "__main__":
    main()
