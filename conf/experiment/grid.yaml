# @package _global_
# The paper's full grid (covers Table II, gives Table III): particles 5..25 x iterations 10..50,
# 10 seeds (the report tests the paper's claims over them; seed=0 for a one-seed grid).
# Largest budgets and the costlier CSMC first, so that the two workers finish together.
name: grid
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      controller: csmc,msmc
      algo: pso,psogsa,gsa
      particles: range(25,4,-5)
      iterations: range(50,9,-10)
      seed: range(0,10)
