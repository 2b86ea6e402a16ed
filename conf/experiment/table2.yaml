# @package _global_
# Table II and Figures 2-4: both controllers, three optimisers, the paper's three budgets.
name: table2
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      controller: msmc,csmc
      algo: pso,gsa,psogsa
      budget: i5_t10,i15_t30,i25_t50
      seed: 0,1,2,3,4
