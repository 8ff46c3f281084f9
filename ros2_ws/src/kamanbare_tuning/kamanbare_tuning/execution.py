"""The execution layer of sweeps and optimisers: one ``map`` over cases, on local processes or Ray.

``make_executor(ray=None, jobs=N)`` gives a :class:`LocalExecutor` (a process pool of N workers;
N = 1 runs in this process); ``ray='auto'`` or an address (``ray://host:10001``, ``host:6379``)
gives a :class:`RayExecutor` that connects to that cluster (``ray.init(address=...)``), and
``ray='local:N'`` starts a private local Ray instance with N CPUs (tests, benchmarks). Ray is
imported only by a RayExecutor: it is a heavy import and optional.

``map(fn, cases)`` returns the results in the order of the cases; ``fn`` must be importable by name
(a module-level function) so that a worker process or a Ray worker can run it. A case whose
function raises gives an :class:`Failed` result carrying the error text instead of stopping the
others. Progress goes to a progress bar (tqdm when installed, else a plain one on stderr).
"""

from __future__ import annotations

from concurrent.futures import ProcessPoolExecutor, as_completed
from dataclasses import dataclass
import os
import sys
import time
import traceback


@dataclass
class Failed:
    """A case whose function raised: the error, for the result table."""
    error: str


def _call(fn, case):
    try:
        return fn(case)
    except Exception as exc:  # a failed case is a result, not the end of the sweep
        return Failed(f'{type(exc).__name__}: {exc}\n{traceback.format_exc(limit=3)}')


class _PlainBar:
    def __init__(self, total: int, desc: str, stream=sys.stderr):
        self.total, self.desc, self.n, self.stream = total, desc, 0, stream
        self.t0 = time.monotonic()
        self._draw()

    def _draw(self):
        width = 30
        filled = int(width * self.n / max(self.total, 1))
        rate = self.n / max(time.monotonic() - self.t0, 1e-9)
        self.stream.write(f'\r{self.desc}: [{"#" * filled}{"." * (width - filled)}] {self.n}/{self.total} '
                          f'({rate * 60:.1f}/min)')
        self.stream.flush()

    def update(self, k: int = 1):
        self.n += k
        self._draw()

    def close(self):
        self.stream.write('\n')
        self.stream.flush()


def progress_bar(total: int, desc: str = 'runs', enabled: bool = True):
    if not enabled:
        return _NoBar()
    try:
        from tqdm import tqdm
        return tqdm(total=total, desc=desc, unit='run', file=sys.stderr, dynamic_ncols=True)
    except ImportError:
        return _PlainBar(total, desc)


class _NoBar:
    def update(self, k: int = 1):
        pass

    def close(self):
        pass


class LocalExecutor:
    """Processes on this machine (``jobs`` of them; 1: in this process, no pool)."""

    def __init__(self, jobs: int | None = None):
        jobs = (os.cpu_count() or 1) if jobs is None else int(jobs)
        if jobs < 1:
            raise ValueError(f'jobs must be >= 1, got {jobs}')
        self.jobs = jobs
        self.name = f'local pool of {jobs} process{"es" if jobs > 1 else ""}'
        self._pool = None

    def map(self, fn, cases, progress: bool = True, desc: str = 'runs') -> list:
        cases = list(cases)
        bar = progress_bar(len(cases), desc, progress)
        out = [None] * len(cases)
        try:
            if self.jobs == 1 or len(cases) <= 1:
                for i, case in enumerate(cases):
                    out[i] = _call(fn, case)
                    bar.update()
                return out
            if self._pool is None:
                self._pool = ProcessPoolExecutor(self.jobs)
            futures = {self._pool.submit(_call, fn, case): i for i, case in enumerate(cases)}
            for f in as_completed(futures):
                out[futures[f]] = f.result()
                bar.update()
            return out
        finally:
            bar.close()

    def close(self):
        if self._pool is not None:
            self._pool.shutdown()
            self._pool = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


class RayExecutor:
    """Tasks on a Ray cluster: ``address`` 'auto' (the running cluster), a cluster address, or
    'local:N' (a private local instance with N CPUs, shut down by :meth:`close`)."""

    def __init__(self, address: str = 'auto'):
        try:
            import ray
        except ImportError:
            raise ValueError('Ray is not installed (pip install -r requirements.txt installs the pinned ray)') from None
        self.ray = ray
        self._own = False
        if not ray.is_initialized():
            if address.startswith('local:'):
                try:
                    cpus = int(address.split(':', 1)[1])
                except ValueError:
                    raise ValueError(f'--ray local:N needs a number of CPUs, got {address!r}') from None
                if cpus < 1:
                    raise ValueError('--ray local:N needs N >= 1')
                ray.init(num_cpus=cpus, include_dashboard=False, log_to_driver=False,
                         runtime_env={'env_vars': _worker_env()})
                self._own = True
            else:
                try:
                    ray.init(address=address, log_to_driver=False, runtime_env={'env_vars': _worker_env()})
                except (ConnectionError, RuntimeError) as exc:
                    raise ValueError(f'cannot connect to the Ray cluster at {address!r}: {exc}') from None
                self._own = True
        cpus = int(ray.cluster_resources().get('CPU', 0))
        self.workers = max(cpus, 1)
        self.name = f'Ray ({address}, {cpus} CPU{"s" if cpus != 1 else ""})'
        self._remote = ray.remote(num_cpus=1)(_call)

    def map(self, fn, cases, progress: bool = True, desc: str = 'runs') -> list:
        cases = list(cases)
        bar = progress_bar(len(cases), desc, progress)
        try:
            refs = [self._remote.remote(fn, case) for case in cases]
            index = {r: i for i, r in enumerate(refs)}
            out = [None] * len(cases)
            pending = list(refs)
            while pending:
                done, pending = self.ray.wait(pending, num_returns=1)
                for r in done:
                    out[index[r]] = self.ray.get(r)
                    bar.update()
            return out
        finally:
            bar.close()

    def close(self):
        if self._own:
            self.ray.shutdown()
            self._own = False

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.close()


def _worker_env() -> dict:
    """What a Ray worker on this machine needs to import the workspace's packages."""
    keep = ('PYTHONPATH', 'AMENT_PREFIX_PATH', 'LD_LIBRARY_PATH', 'OPENBLAS_CORETYPE', 'OPENBLAS_L2_SIZE')
    return {k: os.environ[k] for k in keep if k in os.environ}


def make_executor(ray: str | None = None, jobs: int | None = None):
    if ray:
        return RayExecutor(ray)
    return LocalExecutor(jobs)
