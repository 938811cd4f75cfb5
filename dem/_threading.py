"""Which numba threading layer the DEM's parallel kernels run on.

numba picks TBB first when the ``tbb`` wheel is installed, and it is, as a dependency of MKL
(pypardiso). TBB workers spin while they wait; on a machine with as many busy cores as threads
(2 here, or any shared node) a 2-thread DEM run then ran at the speed of one thread or slower.
OpenMP with a passive wait policy and numba's own workqueue do not spin, so they come first
here. A user's choice wins: ``NUMBA_THREADING_LAYER`` or ``NUMBA_THREADING_LAYER_PRIORITY`` in the
environment leaves numba's configuration alone, and ``OMP_WAIT_POLICY`` is only set if unset.
The layer is fixed by numba at the first parallel launch of the process; this runs at import of
`dem`, before any of its kernels."""

from __future__ import annotations

import os

PREFERRED_LAYERS = ("omp", "workqueue", "tbb")


def prefer_non_spinning_layer() -> bool:
    """Put OpenMP (passive wait) and workqueue before TBB unless the environment chose a
    layer; returns whether numba's priority was changed."""
    if "NUMBA_THREADING_LAYER" in os.environ or "NUMBA_THREADING_LAYER_PRIORITY" in os.environ:
        return False
    import numba

    if numba.config.THREADING_LAYER != "default":  # set in code before us
        return False
    os.environ.setdefault("OMP_WAIT_POLICY", "passive")  # read when the OpenMP runtime starts
    numba.config.THREADING_LAYER_PRIORITY = list(PREFERRED_LAYERS)
    return True


class WorkerPace:
    """How many threads run a multi-thread simulation's next block of steps, from measured speed.

    A run with ``n_threads = n > 1`` always splits its work into the same n chunks (that, not the
    thread count, fixes the arithmetic, so results never depend on this choice), but the chunks
    can run on n threads or one after the other on one. A parallel region ends only when every
    thread has finished its chunk, so on a machine whose other cores are busy each region waits
    for a descheduled thread and n threads can be many times slower than one (measured on the
    settled 5,000-grain bed: 2 threads 0.12x one thread with the other core busy). So the
    driver times every block of steps, runs with the faster of 1 and n threads (seconds per
    step, last measurement of each), and re-measures the other every `interval` seconds with a
    short probe of about `PROBE_SECONDS`, backing off (doubling up to `MAX_INTERVAL`) while the
    probe keeps losing. Blocks are capped at `BLOCK_SECONDS` so that a change in the machine's
    load is seen within that time.
    """

    PROBE_SECONDS = 0.03
    BLOCK_SECONDS = 2.0
    FIRST_INTERVAL = 2.0
    MAX_INTERVAL = 64.0
    FIRST_PROBE_STEPS = 20

    def __init__(self, n_threads: int, clock=None):
        import time

        self.n_threads = int(n_threads)
        self.clock = clock if clock is not None else time.monotonic
        self.cost: dict[int, float | None] = {self.n_threads: None, 1: None}  # s per step
        self.interval = self.FIRST_INTERVAL
        self.next_probe = 0.0
        self._probing: int | None = None

    def best(self) -> int:
        """The thread count measured fastest so far (n_threads while unmeasured)."""
        a, b = self.cost[self.n_threads], self.cost[1]
        if a is None or b is None:
            return self.n_threads
        return 1 if b < a else self.n_threads

    def choose(self, block: int) -> tuple[int, int]:
        """(threads, steps) for the next block of at most ``block`` steps."""
        for k in (self.n_threads, 1):  # measure each count once first
            if self.cost[k] is None:
                self._probing = k
                return k, min(block, self.FIRST_PROBE_STEPS)
        best = self.best()
        other = 1 if best != 1 else self.n_threads
        if self.clock() >= self.next_probe:
            self._probing = other
            return other, min(block, max(1, int(self.PROBE_SECONDS / self.cost[best])))
        self._probing = None
        return best, min(block, max(1, int(self.BLOCK_SECONDS / self.cost[best])))

    def record(self, threads: int, steps: int, seconds: float) -> None:
        """Measured: ``steps`` steps on ``threads`` threads took ``seconds``."""
        if steps <= 0:
            return
        before = self.best() if None not in self.cost.values() else None
        self.cost[threads] = seconds / steps
        if self._probing is not None and None not in self.cost.values():
            if before is not None and self.best() == before:
                self.interval = min(2.0 * self.interval, self.MAX_INTERVAL)  # the probe lost
            else:
                self.interval = self.FIRST_INTERVAL
            self.next_probe = self.clock() + self.interval
        self._probing = None
