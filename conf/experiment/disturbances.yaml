# @package _global_
# Robustness to the mismatched load: F_L from 0 to 10500 N at the largest budget.
name: disturbances
particles: 25
iterations: 50
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      controller: csmc,msmc
      algo: pso,gsa,psogsa
      disturbance: 0.0,2500.0,5000.0,7500.0,10500.0
      seed: 0,1,2
