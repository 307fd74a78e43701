"""JAX on one CPU thread: what a driver sets before JAX starts its CPU backend (as torch.set_num_threads(1)).

XLA_FLAGS turns off Eigen's multi-threaded kernels; PJRT_NPROC=1 sizes XLA's CPU thread pool to one thread (by
default it has one per core and runs independent kernels side by side, and its idle threads spin)."""

from __future__ import annotations

import os

ONE_THREAD = {"XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1", "PJRT_NPROC": "1"}


def use_one_thread() -> None:
    """Set ONE_THREAD's variables the user has not set; no effect once JAX has computed something."""
    for name, value in ONE_THREAD.items():
        os.environ.setdefault(name, value)
