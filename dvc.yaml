# dvc repro: the paper's grid and the disturbance study (10 seeds each), the fair comparison and
# the robustness study (10 seeds each) -> Tables II/III -> Figures 2-4, heat maps, convergence
# -> the report that tests the paper's claims under each set of assumptions.
stages:
  grid:
    cmd: python -m pipeline run experiment=grid
    deps:
      - eha
      - conf
      - pipeline/__main__.py
      - pipeline/config.py
      - pipeline/sweep.py
      - pipeline/job.py
      - pipeline/objective.py
      - pipeline/validation.py
      - pipeline/results.py
      - pipeline/recording.py
      - pipeline/io.py
    params:
      - conf/config.yaml:
          - disturbance
          - duration
          - sample_time
      - conf/experiment/grid.yaml:
          - hydra.sweeper.params
    outs:
      # persist: an interrupted or repeated repro resumes; finished jobs are skipped by hash
      - outputs/grid:
          persist: true
  disturbances:
    cmd: python -m pipeline run experiment=disturbances
    deps:
      - eha
      - conf
      - pipeline/__main__.py
      - pipeline/config.py
      - pipeline/sweep.py
      - pipeline/job.py
      - pipeline/objective.py
      - pipeline/validation.py
      - pipeline/results.py
      - pipeline/recording.py
      - pipeline/io.py
    params:
      - conf/config.yaml:
          - duration
          - sample_time
      - conf/experiment/disturbances.yaml:
          - particles
          - iterations
          - hydra.sweeper.params
    outs:
      - outputs/disturbances:
          persist: true
  fair:
    cmd: python -m pipeline run experiment=fair
    deps:
      - eha
      - conf
      - pipeline/__main__.py
      - pipeline/config.py
      - pipeline/sweep.py
      - pipeline/job.py
      - pipeline/objective.py
      - pipeline/validation.py
      - pipeline/results.py
      - pipeline/recording.py
      - pipeline/io.py
    params:
      - conf/config.yaml:
          - duration
          - sample_time
          - ensemble
          - validation
      - conf/experiment/fair.yaml:
          - objective
          - hydra.sweeper.params
    outs:
      - outputs/fair:
          persist: true
  robustness:
    cmd: python -m pipeline run experiment=robustness
    deps:
      - eha
      - conf
      - pipeline/__main__.py
      - pipeline/config.py
      - pipeline/sweep.py
      - pipeline/job.py
      - pipeline/objective.py
      - pipeline/validation.py
      - pipeline/results.py
      - pipeline/recording.py
      - pipeline/io.py
    params:
      - conf/config.yaml:
          - duration
          - sample_time
          - validation
      - conf/experiment/robustness.yaml:
          - validation.stress
          - hydra.sweeper.params
    outs:
      - outputs/robustness:
          persist: true
  tables:
    cmd: python -m pipeline tables outputs/grid --out outputs/tables --metrics outputs/metrics.json
    deps:
      - pipeline/tables.py
      - pipeline/data
      - outputs/grid
    outs:
      - outputs/tables
    metrics:
      - outputs/metrics.json:
          cache: false
  figures:
    cmd: python -m pipeline figures outputs/grid --out outputs/figures
    deps:
      - pipeline/figures.py
      - outputs/grid
    outs:
      - outputs/figures
  report:
    cmd: python -m pipeline report outputs/grid outputs/disturbances --fair outputs/fair --robustness
      outputs/robustness --out outputs/report
    deps:
      - pipeline/report.py
      - pipeline/tables.py
      - pipeline/data
      - outputs/grid
      - outputs/disturbances
      - outputs/fair
      - outputs/robustness
    outs:
      - outputs/report
