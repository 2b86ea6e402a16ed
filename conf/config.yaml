# Primary config of `python -m pipeline run`: one tuning job, or a sweep with -m.
defaults:
  - schema
  - plant: eha
  - controller: msmc
  - algo: psogsa
  - reference: square
  - _self_             # before the presets below, so that they override its values
  - budget: null
  - experiment: null
  - override hydra/launcher: pipeline_joblib
  - override hydra/help: pipeline

name: default          # sweep folder: outputs/<name>/<job>
disturbance: 10500.0   # constant load force F_L, N
duration: 8.0          # run length T, s
sample_time: 0.001     # SSE sampling period Ts, s
particles: 25          # agents per iteration
iterations: 50         # optimiser iterations
seed: 0                # numpy Generator seed of the optimiser
record_population: true  # log every iteration's population to recording.rrd
force: false           # recompute a job even if its result.json is up to date
gains: null            # [c1, c2, Q, K] for `evaluate`

hydra:
  run:
    dir: outputs/${name}/${controller.name}_${algo.name}-${algo.variant}_i${particles}_t${iterations}_F${disturbance}_s${seed}
  sweep:
    dir: outputs/${name}
    subdir: ${controller.name}_${algo.name}-${algo.variant}_i${particles}_t${iterations}_F${disturbance}_s${seed}
  job:
    chdir: false
