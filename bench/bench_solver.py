"""Solver benchmark: the rig scenario (one car, 8 modes, dt 5e-4 s) with both schemes.

Prints the real-time factor (simulated seconds per wall second) and the time per step.
Run by hand: `make bench` or `.venv/bin/python bench/bench_solver.py [--repeat N]`.
"""
import argparse
import copy
import time

import numpy as np

from vbi_ros.model import Simulation, parse_scenario
from vbi_ros.model.scenario import example_scenario


def run(scheme: str, repeat: int):
    sc = copy.deepcopy(example_scenario())
    sc["solver"]["scheme"] = scheme
    scen = parse_scenario(sc)
    basis = scen.basis()
    walls, res = [], None
    for _ in range(repeat):
        sim = Simulation(basis, scen.vehicle_set(), scen.settings)
        t0 = time.perf_counter()
        res = sim.run()
        walls.append(time.perf_counter() - t0)
    wall = min(walls)
    sim_t = res.t[-1] - res.t[0]
    its = float(np.mean(res.iterations[1:])) if scheme == "iterative" else float("nan")
    return wall, sim_t, res.n_steps, its


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--repeat", type=int, default=3)
    args = ap.parse_args()
    print("rig scenario: one rigid car (4.335 kg), 4 x 0.9 m spans, 8 FE modes, dt = 5e-4 s, contact loss on")
    out = {}
    for scheme in ("coupled", "iterative"):
        wall, sim_t, n, its = run(scheme, args.repeat)
        out[scheme] = wall
        extra = f", {its:.2f} iterations/step" if scheme == "iterative" else ""
        print(f"{scheme:9s}: {n} steps, {sim_t:.3f} s simulated in {wall:.3f} s wall -> "
              f"{sim_t / wall:7.2f}x real time, {1e6 * wall / n:7.1f} us/step{extra}")
    print(f"iterative / coupled wall-time ratio: {out['iterative'] / out['coupled']:.2f}")


if __name__ == "__main__":
    main()
