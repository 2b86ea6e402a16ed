# @package _global_
# The paper's full grid (covers Table II, gives Table III): particles 5..25 x iterations 10..50.
name: grid
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      controller: msmc,csmc
      algo: pso,gsa,psogsa
      particles: range(5,26,5)
      iterations: range(10,51,10)
      seed: "0"
