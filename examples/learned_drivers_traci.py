"""Learned ql-k drivers in your own traci loop (the README example; run from the repo root)."""
import sys

import traci

import sumo_scenarios
from bridge import LearnedDrivers

out = sys.argv[1] if len(sys.argv) > 1 else "learned_run"
scenario = sumo_scenarios.get("dr_chn_merging_zs")  # any network: sumo_scenarios.merge_zone(net)
traci.start(sumo_scenarios.sumo_args(scenario, seed=1, extra=["--no-warnings", "true"]))
drivers = LearnedDrivers("results/paper/stages/learn/models/qlk.json", scenario.merge_zone(),
                         traci, seed=1)
traci.addStepListener(drivers)  # or call drivers.step() after each traci.simulationStep()
while traci.simulation.getTime() < 120.0:
    traci.simulationStep()
traci.close()  # gives the cars still driven back to SUMO
drivers.write(out)  # steps.csv, interactions.csv, run.json, as `qlk-sumo simulate` writes
print(f"{len(drivers.interactions)} merge pairs driven by the learned model -> {out}")
