# @package _global_
# Table II and Figures 2-4: both controllers, three optimisers, the paper's three budgets.
# Costlier jobs first (CSMC, large budgets), so that the two workers finish together.
name: table2
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      controller: csmc,msmc
      algo: pso,gsa,psogsa
      budget: i25_t50,i15_t30,i5_t10
      seed: 0,1,2,3,4
