# dvc repro: the paper's grid and the disturbance study (10 seeds each) -> Tables II/III ->
# Figures 2-4, heat maps, convergence -> the report that tests the paper's claims.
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
    cmd: python -m pipeline report outputs/grid outputs/disturbances --out outputs/report
    deps:
      - pipeline/report.py
      - pipeline/tables.py
      - pipeline/data
      - outputs/grid
      - outputs/disturbances
    outs:
      - outputs/report
