"""Where an experiment's runs execute: one after another in this process, or as Ray tasks on a cluster.

Both executors have one interface: `map(fn, jobs, started)` runs `fn(job)` for every job and yields an `Outcome`
per job as it finishes. A job that raises becomes a failed Outcome (its error and traceback), never an exception
that stops the other jobs. Ray is imported only by `RayExecutor.start` (the `prefnav[ray]` extra).
"""

from __future__ import annotations

import os
import shutil
import socket
import tempfile
import time
import traceback
from collections.abc import Callable, Iterator, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any, Protocol

import prefnav
from prefnav.errors import UsageError

RAY_INSTALL_HINT = "pip install 'prefnav[ray]'"
# Each Ray worker computes on one thread: torch, OpenMP / BLAS and XLA (JAX) are told so before they load.
SINGLE_THREAD_ENV = {"OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                     "XLA_FLAGS": "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1"}
GCS_WAIT_ENV = "RAY_gcs_server_port_wait_time_s"  # how many times a driver tries to reach a cluster's GCS
WAIT_S = 1.0  # longest wait for a task before the driver looks at signals again
NO_JOB_STARTED: Callable[[Any], None] = lambda job: None  # noqa: E731


@dataclass(frozen=True)
class Outcome:
    """How one job ended: its value, or the error that stopped it; wall and CPU seconds where it ran."""

    job: Any
    value: Any = None
    error: str | None = None  # one line, "ValueError: ..."; None when the job succeeded
    traceback: str = ""
    wall_s: float = 0.0
    cpu_s: float = 0.0  # CPU seconds of the process that ran the job (all its threads) while it ran
    host: str = ""

    def __post_init__(self) -> None:
        if self.wall_s < 0 or self.cpu_s < 0:
            raise ValueError(f"wall_s and cpu_s must be >= 0, got {self.wall_s}, {self.cpu_s}")

    @property
    def ok(self) -> bool:
        return self.error is None


class Executor(Protocol):
    """Runs jobs and yields their Outcomes as they finish; `in_process`: fn may hold callbacks into this process."""

    in_process: bool

    def map(self, fn: Callable[[Any], Any], jobs: Sequence[Any],
            started: Callable[[Any], None] = NO_JOB_STARTED) -> Iterator[Outcome]: ...


def one_line(exc: BaseException) -> str:
    """`Type: first line of the message`, the error of a failed Outcome."""
    text = str(exc).strip().splitlines()
    return f"{type(exc).__name__}: {text[0]}" if text else type(exc).__name__


def call(fn: Callable[[Any], Any], job: Any) -> Outcome:
    """fn(job) timed, an exception caught into the Outcome (KeyboardInterrupt and SystemExit pass)."""
    t0, c0 = time.perf_counter(), time.process_time()
    value, error, tb = None, None, ""
    try:
        value = fn(job)
    except Exception as exc:
        error, tb = one_line(exc), traceback.format_exc()
    return Outcome(job=job, value=value, error=error, traceback=tb, wall_s=round(time.perf_counter() - t0, 3),
                   cpu_s=round(time.process_time() - c0, 3), host=socket.gethostname())


class InProcessExecutor:
    """Each job in this process, in the order given; `started` is called just before each one runs."""

    in_process = True

    def __enter__(self) -> InProcessExecutor:
        return self

    def __exit__(self, *exc: object) -> None:
        return None

    def map(self, fn: Callable[[Any], Any], jobs: Sequence[Any],
            started: Callable[[Any], None] = NO_JOB_STARTED) -> Iterator[Outcome]:
        for job in jobs:
            started(job)
            yield call(fn, job)


@dataclass(frozen=True)
class RaySettings:
    """A Ray cluster for the runs: `address` None starts a local one of `num_cpus` (default: this machine's
    cores); each job asks for `cpus` CPUs and `gpus` GPUs; a job whose worker dies is retried `max_retries` times."""

    address: str | None = None
    num_cpus: int | None = None
    cpus: float = 1.0
    gpus: float = 0.0
    max_retries: int = 1
    connect_timeout_s: float = 5.0
    log_to_driver: bool = True

    def __post_init__(self) -> None:
        if self.address is not None and not self.address.strip():
            raise ValueError("the Ray address is empty: give HOST:PORT, or no address for a local cluster")
        if self.num_cpus is not None and self.num_cpus < 1:
            raise ValueError(f"num_cpus must be >= 1, got {self.num_cpus}")
        if self.address is not None and self.num_cpus is not None:
            raise ValueError("num_cpus sizes a local cluster; an existing cluster at an address has its own")
        if not (self.cpus > 0 and self.gpus >= 0 and self.max_retries >= 0 and self.connect_timeout_s > 0):
            raise ValueError("need cpus > 0, gpus >= 0, max_retries >= 0 and connect_timeout_s > 0")


def import_ray():
    """The ray module, or a one-line UsageError saying how to install it."""
    try:
        import ray
    except ImportError as exc:
        raise UsageError(f"--executor ray needs Ray, which is not installed ({exc}): {RAY_INSTALL_HINT}") from None
    return ray


def check_reachable(address: str, timeout_s: float) -> None:
    """A UsageError unless a TCP connection to the address's host:port opens within timeout_s ("auto" is Ray's
    own lookup of a cluster started on this machine and is left to it)."""
    if address == "auto":
        return
    where = address.removeprefix("ray://")
    host, sep, port = where.rpartition(":")
    if "://" in where or not sep or not host or not port.isdigit():
        raise UsageError(f"the Ray address {address!r} is not HOST:PORT (the address `ray start --head` prints, "
                         "port 6379 unless it was given another)")
    try:
        socket.create_connection((host.strip("[]"), int(port)), timeout=timeout_s).close()
    except OSError as exc:
        raise UsageError(f"no Ray cluster answers at {address} ({exc}): start one with `ray start --head` "
                         "or check the address") from None


def package_root() -> str:
    """The folder prefnav is imported from (what a local cluster's workers put first on their path)."""

    return str(Path(prefnav.__file__).resolve().parents[1])


def single_threaded() -> None:
    """Run this process's numerics on one thread (torch, OpenCV); env vars cover OpenMP, BLAS and XLA."""
    for name, value in SINGLE_THREAD_ENV.items():
        os.environ.setdefault(name, value)
    try:
        import torch

        torch.set_num_threads(1)
    except ImportError:
        pass
    try:
        import cv2

        cv2.setNumThreads(1)
    except ImportError:
        pass


def ray_call(fn: Callable[[Any], Any], job: Any) -> Outcome:
    """The body of every Ray task: one thread, then `call`."""
    single_threaded()
    return call(fn, job)


class RayExecutor:
    """Each job a Ray task (its CPUs and GPUs declared); outcomes gathered as the tasks finish. A context manager:
    entering connects (or starts the local cluster), leaving disconnects (and shuts a local cluster down); a process
    already connected to Ray keeps its connection, which the executor uses and leaves up."""

    in_process = False

    def __init__(self, settings: RaySettings = RaySettings()):
        self.settings = settings
        self._ray = None
        self._owned = False
        self._temp_dir: str | None = None

    def __enter__(self) -> RayExecutor:
        self.start()
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def start(self) -> None:
        """Connect to the cluster at the address, or start a local one; a UsageError when that cannot be done."""
        ray = import_ray()
        self._owned = not ray.is_initialized()
        if self._owned:
            self._start_local(ray) if self.settings.address is None else self._join(ray)
        self._ray = ray
        have = ray.cluster_resources().get("GPU", 0.0)
        if self.settings.gpus > have:
            self.close()
            raise UsageError(f"each run asks for {self.settings.gpus:g} GPU, but the Ray cluster has {have:g}")

    def _init_kwargs(self, **env: str) -> dict[str, Any]:
        import logging

        return {"runtime_env": {"env_vars": {**SINGLE_THREAD_ENV, **env}}, "log_to_driver": self.settings.log_to_driver,
                "logging_level": logging.WARNING}

    def _start_local(self, ray) -> None:
        """A cluster of this machine's cores whose workers import prefnav from where this process does."""
        path = os.pathsep.join(p for p in (package_root(), os.environ.get("PYTHONPATH")) if p)
        self._temp_dir = tempfile.mkdtemp(prefix="prefnav-ray-", dir="/tmp")  # short: Ray's socket paths
        # worker_niceness 0: the runs keep this process's priority (Ray's default puts workers 15 below it, so on a
        # shared machine everyone else's work would come first)
        ray.init(address="local", num_cpus=self.settings.num_cpus or os.cpu_count() or 1, include_dashboard=False,
                 _temp_dir=self._temp_dir, _system_config={"worker_niceness": 0},
                 **self._init_kwargs(PYTHONPATH=path))

    def _join(self, ray) -> None:
        """Join the cluster at the address (its nodes import their own installed prefnav)."""
        address = self.settings.address
        check_reachable(address, self.settings.connect_timeout_s)
        ours = GCS_WAIT_ENV not in os.environ  # an open port that is not Ray: one attempt (~15 s), not twenty
        if ours:
            os.environ[GCS_WAIT_ENV] = "1"
        try:
            ray.init(address=address, **self._init_kwargs())
        except (ConnectionError, RuntimeError) as exc:
            raise UsageError(f"could not join the Ray cluster at {address}: {one_line(exc)}") from None
        finally:
            if ours:
                os.environ.pop(GCS_WAIT_ENV, None)

    def close(self) -> None:
        """Disconnect; a local cluster's processes stop and its temporary folder goes."""
        if self._ray is not None and self._owned and self._ray.is_initialized():
            self._ray.shutdown()
        self._ray = None
        if self._temp_dir is not None:
            shutil.rmtree(self._temp_dir, ignore_errors=True)
            self._temp_dir = None

    def map(self, fn: Callable[[Any], Any], jobs: Sequence[Any],
            started: Callable[[Any], None] = NO_JOB_STARTED) -> Iterator[Outcome]:
        """Submit every job at once (`started` as each is submitted), then yield outcomes as tasks finish; tasks
        still pending when the caller stops (Ctrl-C) are cancelled."""
        if self._ray is None:
            raise RuntimeError("RayExecutor.map before start (use it as a context manager)")
        ray, s = self._ray, self.settings
        task = ray.remote(ray_call).options(num_cpus=s.cpus, num_gpus=s.gpus, max_retries=s.max_retries)
        refs = {}
        for job in jobs:
            refs[task.remote(fn, job)] = job
            started(job)
        pending = list(refs)
        try:
            while pending:
                ready, pending = ray.wait(pending, num_returns=1, timeout=WAIT_S)  # Ctrl-C is seen between waits
                for ref in ready:
                    try:
                        outcome = ray.get(ref)
                    except ray.exceptions.RayError as exc:  # the worker died or the task could not run
                        outcome = Outcome(job=refs[ref], error=one_line(exc), traceback=str(exc))
                    yield outcome
        finally:
            for ref in pending:
                ray.cancel(ref, force=True)
