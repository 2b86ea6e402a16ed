"""A Ray worker's setup for the pipeline's jobs (``hydra/launcher=ray``,
``conf/hydra/launcher/ray.yaml``): Ray calls :func:`setup` in each worker process of the sweep
before its first job (``runtime_env.worker_process_setup_hook``).

Ray starts its workers in the folder the node's ``ray start`` ran in, with the node's
environment; Hydra makes a job's folder (``outputs/<name>/<job>``) relative to the working
directory, and the pipeline's jobs look for their launcher in the environment. The launcher
passes its folder, pid and host in ``runtime_env.env_vars``.
"""

from __future__ import annotations

import os

#: The launching process's working directory, set by conf/hydra/launcher/ray.yaml.
CWD_ENV = "EHA_SWEEP_CWD"


def setup() -> None:
    """Enter the launcher's working directory.

    Raises
    ------
    RuntimeError
        When this node has no such folder: the sweep folder must be on a filesystem that
        every node mounts at the same path.
    """
    cwd = os.environ.get(CWD_ENV)
    if not cwd:
        return
    try:
        os.chdir(cwd)
    except OSError as exc:
        raise RuntimeError(
            f"this Ray node cannot enter the sweep's working directory {cwd} ({exc.strerror or exc}): "
            f"the sweep folder must be on a filesystem that every node of the cluster mounts at the "
            f"same path") from None
