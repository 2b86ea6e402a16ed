# hydra/launcher=ray: Hydra's Ray launcher (hydra-ray-launcher, the `ray` extra) on an existing
# Ray cluster, one Ray task (1 CPU) per job. This file takes the place of the plugin's own `ray`
# config (the same keys: _target_, ray.init, ray.remote), with what the pipeline's jobs need on
# a Ray worker, whose process is the raylet's child, not the launcher's:
#   - the launcher's folder as the worker's working directory (Ray starts workers in the folder
#     `ray start` ran in; Hydra's job folders, outputs/<name>/<job>, are relative to it), and the
#     launcher's pid and host, which a job on the same machine uses to stop the sweep on a full
#     disk (pipeline/ray_worker.py, run in each worker before its first job);
#   - object_store_memory unset: the plugin sets 75 MB when it is missing, which ray.init refuses
#     when it connects to an existing cluster.
# Which cluster: ray.init.address (README, "On a Ray cluster"). `auto` is the RAY_ADDRESS
# variable or else a cluster running on this machine (`ray start`), and an error if there is
# none; host:port names a head node; null is `auto` but starts a throwaway local Ray instance
# where there is no cluster.
_target_: hydra_plugins.hydra_ray_launcher.ray_launcher.RayLauncher
ray:
  init:
    address: auto
    object_store_memory: null
    runtime_env:
      worker_process_setup_hook: pipeline.ray_worker.setup
      env_vars:
        EHA_SWEEP_CWD: ${hydra.runtime.cwd}
        EHA_SWEEP_PID: ${oc.env:EHA_SWEEP_PID,""}
        EHA_SWEEP_HOST: ${oc.env:EHA_SWEEP_HOST,""}
  remote:
    num_cpus: 1        # jobs at once: the cluster's CPUs
    max_retries: 3     # Ray runs a job again when its worker process dies (Ray's default)
