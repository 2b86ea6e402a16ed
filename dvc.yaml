# dvc repro: the paper's grid and the disturbance study (10 seeds each), the fair comparison and
# the robustness study and the baselines (DE, CMA-ES, random search; 10 seeds each) -> Tables II/III -> Figures 2-4, heat maps, convergence
# -> the report that tests the paper's claims under each set of assumptions. `smoke` is a study
# in seconds for trying DVC (`dvc exp run smoke -S smoke.duration=0.4`).
# Heavy outs (the sweep folders) live in the DVC cache; the small final ones (tables, figures,
# report, metrics) are committed to git (cache: false), so a fresh clone shows them.
# The five sweep stages are frozen (frozen: true): their outs in dvc.lock are the sweeps of
# 0.4.0, recomputed on 2026-12-18 in 49 minutes on this machine. tables, figures and report, made from those sweeps,
# are frozen with them: their inputs are in the cache of the machine that ran the sweeps, not in
# a clone, and a stage whose input is missing stops even `dvc repro --dry` (treeverse/dvc#9021).
# `dvc status` does not compare a frozen stage's code deps; `dvc repro` does not run it. To
# rebuild everything from scratch (or after `dvc pull` from a remote that has the sweeps), delete
# the `frozen: true` lines (`dvc unfreeze` cannot rewrite templated stages, treeverse/dvc#6070):
#   sed -i '/^    frozen: true/d' dvc.yaml && dvc repro
stages:
  grid:
    frozen: true  # see the note above `stages:`
    cmd: python -m pipeline run experiment=grid 'seed=${grid.seeds}' duration=${grid.duration}
      runner.on_conflict=replace
    deps:
      - eha
      - conf
      - pipeline/__main__.py
      - pipeline/callbacks.py
      - pipeline/config.py
      - pipeline/sweep.py
      - pipeline/job.py
      - pipeline/launch.py
      - pipeline/worker_job.py
      - pipeline/stopwatch.py
      - pipeline/isolation.py
      - pipeline/limits.py
      - pipeline/locks.py
      - pipeline/objective.py
      - pipeline/validation.py
      - pipeline/results.py
      - pipeline/recording.py
      - pipeline/io.py
      - pipeline/progress.py
    params:
      - grid
      - conf/experiment/grid.yaml:
          - hydra.sweeper.params
    outs:
      # persist: an interrupted or repeated repro resumes; finished jobs are skipped by hash
      - outputs/grid:
          persist: true
  disturbances:
    frozen: true  # see the note above `stages:`
    cmd: python -m pipeline run experiment=disturbances 'seed=${disturbances.seeds}' duration=${disturbances.duration}
      runner.on_conflict=replace
    deps:
      - eha
      - conf
      - pipeline/__main__.py
      - pipeline/callbacks.py
      - pipeline/config.py
      - pipeline/sweep.py
      - pipeline/job.py
      - pipeline/launch.py
      - pipeline/worker_job.py
      - pipeline/stopwatch.py
      - pipeline/isolation.py
      - pipeline/limits.py
      - pipeline/locks.py
      - pipeline/objective.py
      - pipeline/validation.py
      - pipeline/results.py
      - pipeline/recording.py
      - pipeline/io.py
      - pipeline/progress.py
    params:
      - disturbances
      - conf/experiment/disturbances.yaml:
          - particles
          - iterations
          - hydra.sweeper.params
    outs:
      # persist: an interrupted or repeated repro resumes; finished jobs are skipped by hash
      - outputs/disturbances:
          persist: true
  fair:
    frozen: true  # see the note above `stages:`
    cmd: python -m pipeline run experiment=fair 'seed=${fair.seeds}' duration=${fair.duration}
      runner.on_conflict=replace
    deps:
      - eha
      - conf
      - pipeline/__main__.py
      - pipeline/callbacks.py
      - pipeline/config.py
      - pipeline/sweep.py
      - pipeline/job.py
      - pipeline/launch.py
      - pipeline/worker_job.py
      - pipeline/stopwatch.py
      - pipeline/isolation.py
      - pipeline/limits.py
      - pipeline/locks.py
      - pipeline/objective.py
      - pipeline/validation.py
      - pipeline/results.py
      - pipeline/recording.py
      - pipeline/io.py
      - pipeline/progress.py
    params:
      - fair
      - conf/experiment/fair.yaml:
          - objective
          - hydra.sweeper.params
    outs:
      # persist: an interrupted or repeated repro resumes; finished jobs are skipped by hash
      - outputs/fair:
          persist: true
  robustness:
    frozen: true  # see the note above `stages:`
    cmd: python -m pipeline run experiment=robustness 'seed=${robustness.seeds}' duration=${robustness.duration}
      runner.on_conflict=replace
    deps:
      - eha
      - conf
      - pipeline/__main__.py
      - pipeline/callbacks.py
      - pipeline/config.py
      - pipeline/sweep.py
      - pipeline/job.py
      - pipeline/launch.py
      - pipeline/worker_job.py
      - pipeline/stopwatch.py
      - pipeline/isolation.py
      - pipeline/limits.py
      - pipeline/locks.py
      - pipeline/objective.py
      - pipeline/validation.py
      - pipeline/results.py
      - pipeline/recording.py
      - pipeline/io.py
      - pipeline/progress.py
    params:
      - robustness
      - conf/experiment/robustness.yaml:
          - validation.stress
          - hydra.sweeper.params
    outs:
      # persist: an interrupted or repeated repro resumes; finished jobs are skipped by hash
      - outputs/robustness:
          persist: true
  baselines:
    frozen: true  # see the note above `stages:`
    cmd: python -m pipeline run experiment=baselines 'seed=${baselines.seeds}' duration=${baselines.duration}
      runner.on_conflict=replace
    deps:
      - eha
      - conf
      - pipeline/__main__.py
      - pipeline/callbacks.py
      - pipeline/config.py
      - pipeline/sweep.py
      - pipeline/job.py
      - pipeline/launch.py
      - pipeline/worker_job.py
      - pipeline/stopwatch.py
      - pipeline/isolation.py
      - pipeline/limits.py
      - pipeline/locks.py
      - pipeline/objective.py
      - pipeline/validation.py
      - pipeline/results.py
      - pipeline/recording.py
      - pipeline/io.py
      - pipeline/progress.py
    params:
      - baselines
      - conf/experiment/baselines.yaml:
          - hydra.sweeper.params
    outs:
      # persist: an interrupted or repeated repro resumes; finished jobs are skipped by hash
      - outputs/baselines:
          persist: true
  smoke:
    cmd: python -m pipeline run experiment=smoke 'seed=${smoke.seeds}' duration=${smoke.duration}
      runner.on_conflict=replace hydra.sweep.dir=outputs/smoke/jobs && python -m pipeline tables outputs/smoke/jobs --out outputs/smoke/tables
      --metrics outputs/smoke/metrics.json
    deps:
      - eha
      - conf
      - pipeline/__main__.py
      - pipeline/callbacks.py
      - pipeline/config.py
      - pipeline/sweep.py
      - pipeline/job.py
      - pipeline/launch.py
      - pipeline/worker_job.py
      - pipeline/stopwatch.py
      - pipeline/isolation.py
      - pipeline/limits.py
      - pipeline/locks.py
      - pipeline/objective.py
      - pipeline/validation.py
      - pipeline/results.py
      - pipeline/recording.py
      - pipeline/io.py
      - pipeline/progress.py
      - pipeline/tables.py
      - pipeline/schema.py
      - pipeline/data
    params:
      - smoke
      - conf/experiment/smoke.yaml:
          - particles
          - iterations
          - hydra.sweeper.params
    outs:
      - outputs/smoke/jobs:
          persist: true
      - outputs/smoke/tables:
          cache: false
    metrics:
      - outputs/smoke/metrics.json:
          cache: false
  tables:
    frozen: true  # see the note above `stages:`
    cmd: python -m pipeline tables outputs/grid --out outputs/tables --metrics outputs/metrics.json
    deps:
      - pipeline/tables.py
      - pipeline/schema.py
      - pipeline/data
      - outputs/grid
    outs:
      - outputs/tables:
          cache: false
    metrics:
      - outputs/metrics.json:
          cache: false
  figures:
    frozen: true  # see the note above `stages:`
    cmd: python -m pipeline figures outputs/grid --out outputs/figures
    deps:
      - pipeline/figures.py
      - pipeline/tables.py
      - pipeline/schema.py
      - outputs/grid
    outs:
      - outputs/figures:
          cache: false
  report:
    frozen: true  # see the note above `stages:`
    cmd: python -m pipeline report outputs/grid outputs/disturbances --fair outputs/fair --robustness
      outputs/robustness --baselines outputs/baselines --out outputs/report
    deps:
      - pipeline/report.py
      - pipeline/tables.py
      - pipeline/schema.py
      - pipeline/data
      - outputs/grid
      - outputs/disturbances
      - outputs/fair
      - outputs/robustness
      - outputs/baselines
    outs:
      - outputs/report:
          cache: false

# `dvc plots show` / `dvc plots diff`: the convergence curves (median best-so-far SSE of the
# seeds per iteration, one line per controller x algorithm), Table III's budgets, the figures.
plots:
  - Convergence at 25 particles x 50 iterations:
      template: linear
      x: iteration
      y:
        outputs/figures/convergence_i25_t50.csv: [csmc_pso, csmc_gsa, csmc_psogsa, msmc_pso, msmc_gsa, msmc_psogsa]
      x_label: iteration
      y_label: median best-so-far SSE [cm^2]
  - Convergence at 15 particles x 30 iterations:
      template: linear
      x: iteration
      y:
        outputs/figures/convergence_i15_t30.csv: [csmc_pso, csmc_gsa, csmc_psogsa, msmc_pso, msmc_gsa, msmc_psogsa]
  - Convergence at 5 particles x 10 iterations:
      template: linear
      x: iteration
      y:
        outputs/figures/convergence_i5_t10.csv: [csmc_pso, csmc_gsa, csmc_psogsa, msmc_pso, msmc_gsa, msmc_psogsa]
  - Table III, median SSE at each cell's best budget:
      template: bar_horizontal
      x: median
      y:
        outputs/tables/table3_plot.csv: cell
      x_label: median SSE over seeds [cm^2]
  - outputs/figures:
  - outputs/report/table2_boxplots.png:
  - outputs/report/disturbance.png:
