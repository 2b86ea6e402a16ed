app_name: pipeline
header: |
  python -m pipeline run [-m] [-v] [KEY=VALUE ...]   tune the gains of a sliding mode controller
  python -m pipeline evaluate [-v] 'gains=[c1,c2,Q,K]' [KEY=VALUE ...]   simulate one gain set
  python -m pipeline tables|figures|report DIR... (each with --help); eha-tune is the same program
  -m: a sweep (comma lists, range()); -v: the jobs' INFO lines (each iteration) and Hydra's launch
  lines on the console too (always in each job's job.log); a sweep shows one progress bar on a
  terminal, a plain line per 10 % of its jobs (at most every 10 s in between) elsewhere.
  Tab completion (bash): eval "$$(python -m pipeline run -sc install=bash)"
footer: |
  Keys (top level): disturbance (N), duration (s), sample_time (s), particles, iterations,
  seed, gains (evaluate), name (sweep folder outputs/<name>), force (recompute finished jobs),
  record_population.
  Groups: controller=msmc|csmc, algo=pso|gsa|psogsa, plant=eha, reference=square|step|sine,
  budget=i5_t10|i15_t30|i25_t50, experiment=table2|grid|disturbances.
  Per group: controller.bounds.c1=[0,1000] (also c2, Q, K), controller.disturbance_feedforward,
  controller.phi, algo.variant=paper|reference_code, algo.options.<name>=value, plant.u_max=null,
  reference.amplitude / period / omega, solver.rtol (integrator tolerance, default 1e-5),
  solver.method=expm|auto|rodas (default expm: auto plus exact matrix-exponential steps wherever the valve is off
  its limits, 5x at the CSMC optimum; auto: DOP853 where S is outside the boundary layer, rodas: RODAS steps only).
  Sweeps: -m algo=pso,gsa,psogsa particles=5,15,25 seed=range(0,5); launcher:
  hydra/launcher=pipeline_joblib (default: joblib, 2 workers; hydra.launcher.n_jobs=N),
  hydra/launcher=basic (sequential), or on a cluster hydra/launcher=submitit_slurm
  (pip install .[cluster]; hydra.launcher.partition=..., hydra.launcher.timeout_min=...).
template: |
  ${hydra.help.header}

  == Configuration groups ==
  $APP_CONFIG_GROUPS
  == Config ==
  $CONFIG

  ${hydra.help.footer}
