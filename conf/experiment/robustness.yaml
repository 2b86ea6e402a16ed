# @package _global_
# The paper-literal tuning (nominal plant, exact load for the MSMC, continuous control) at the
# Table II budgets, 10 seeds, its best gains scored on the held-out ensemble (validation) and
# there under digital control, a wrong load estimate and varying loads (validation.stress).
name: robustness
validation:
  stress:
    - {label: "digital 1 kHz", sample_time: 0.001}
    - {label: "digital 2 kHz", sample_time: 0.0005}
    - {label: "load estimate x0.8", load_estimate_factor: 0.8}
    - {label: "load step -5 kN at 4 s", load: {kind: step, step: -5000.0, step_time: 4.0}}
    - {label: "sine load +-3 kN, 8 s", load: {kind: sine, amplitude: 3000.0, period: 8.0}}
hydra:
  mode: MULTIRUN
  sweeper:
    params:
      controller: csmc,msmc
      algo: pso,psogsa,gsa
      budget: i25_t50,i15_t30,i5_t10
      seed: range(0,10)
