# @package _global_
# Robustness to the mismatched load: F_L from 0 to 10500 N at 15 particles and 30 iterations,
# 10 seeds.
name: disturbances
particles: 15
iterations: 30
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      controller: csmc,msmc
      algo: pso,gsa,psogsa
      disturbance: 0.0,2500.0,5000.0,7500.0,10500.0
      seed: range(0,10)
