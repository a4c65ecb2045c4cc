"""The live path's plumbing between a node's subscription and its engine (no rclpy, no
torch): what the nodes import at start-up, so that a node without a model (replay) never
loads torch.

* :class:`DropOldestQueue` - the bounded queue from the subscription callback to the
  worker thread (drop-oldest, counted).
* :class:`LatencyStats` - the rolling latency percentiles the nodes report in
  ``/diagnostics``.
* :class:`EngineError` - input an engine cannot place in its stream, by reason (the nodes
  count it under ``invalid.<reason>``).
"""
from __future__ import annotations

from collections import deque
import threading
from typing import Callable, Generic, Iterable, TypeVar

import numpy as np

__all__ = ['DropOldestQueue', 'EngineError', 'LatencyStats']

Q = TypeVar('Q')


class EngineError(ValueError):
    """Input the engine cannot place in its stream (e.g. a packet older than the current
    bin). ``.reason`` is the stable code the nodes count in ``/diagnostics``."""

    def __init__(self, reason: str, message: str):
        super().__init__(message)
        self.reason = reason


class LatencyStats:
    """Rolling latency percentiles (seconds in, milliseconds out) over the last
    ``maxlen`` samples.

    :meth:`percentiles_ms` partitions one copy of the samples for all its percentiles
    (numpy's ``'linear'`` method, ``np.percentile``'s default, equal to it within
    rounding): it runs on the thread that publishes ``/diagnostics`` while the input
    thread waits for the GIL, and ``np.percentile`` took 4-5 times as long.
    """

    def __init__(self, maxlen: int = 4096):
        self._buf: deque[float] = deque(maxlen=maxlen)
        self.count = 0
        self._lock = threading.Lock()

    def add(self, seconds: float) -> None:
        with self._lock:
            self._buf.append(seconds)
            self.count += 1

    def percentiles_ms(self, qs: Iterable[float] = (50, 99)) -> list[float]:
        """Percentiles in ms (NaN when empty)."""
        qs = [float(q) for q in qs]
        with self._lock:
            data = np.fromiter(self._buf, dtype=np.float64)
        n = data.shape[0]
        if n == 0:
            return [float('nan')] * len(qs)
        pos = [q / 100.0 * (n - 1) for q in qs]
        lo = [int(p) for p in pos]
        hi = [min(k + 1, n - 1) for k in lo]
        data.partition(sorted(set(lo + hi)))
        return [float(data[a] + (data[b] - data[a]) * (p - a)) * 1e3
                for p, a, b in zip(pos, lo, hi)]

    def clear(self) -> None:
        with self._lock:
            self._buf.clear()


class DropOldestQueue(Generic[Q]):
    """A thread-safe bounded FIFO that drops the OLDEST item when full and counts it
    (the ``BufferQueue`` of ros-perception's camera_calibration): a burst far above
    capacity keeps memory bounded and the consumer recovers on the newest data.

    Args:
        maxsize: capacity in items (packets).
        droppable: which items may be dropped (default all); a full queue drops the
            oldest droppable item, so rare control items (grasp start/stop) survive.
    """

    def __init__(self, maxsize: int, droppable: Callable[[Q], bool] | None = None):
        if maxsize < 1:
            raise ValueError(f'maxsize must be >= 1, got {maxsize}')
        self.maxsize = maxsize
        self._droppable = droppable
        self._q: deque[Q] = deque()
        self._cv = threading.Condition()
        self.dropped = 0
        self.high_water = 0
        self._closed = False

    def put(self, item: Q) -> bool:
        """Append ``item``; return False if an old item was dropped to make room."""
        with self._cv:
            ok = True
            if len(self._q) >= self.maxsize:
                if self._droppable is None or self._droppable(self._q[0]):
                    self._q.popleft()
                else:
                    for j, old in enumerate(self._q):
                        if self._droppable(old):
                            del self._q[j]
                            break
                self.dropped += 1
                ok = False
            self._q.append(item)
            self.high_water = max(self.high_water, len(self._q))
            self._cv.notify()
            return ok

    def get(self, timeout: float | None = None) -> Q | None:
        """Pop the oldest item, waiting up to ``timeout`` s; None on timeout or close."""
        with self._cv:
            if not self._q and not self._closed:
                self._cv.wait(timeout)
            if not self._q:
                return None
            return self._q.popleft()

    def get_batch(self, max_items: int, timeout: float | None = None) -> list[Q]:
        """Pop up to ``max_items`` oldest items (waiting up to ``timeout`` s for the
        first); ``[]`` on timeout or close. A consumer that fell behind catches up in
        batches instead of paying per-item overhead."""
        with self._cv:
            if not self._q and not self._closed:
                self._cv.wait(timeout)
            n = min(len(self._q), max_items)
            return [self._q.popleft() for _ in range(n)]

    def close(self) -> None:
        """Wake every waiting consumer (shutdown)."""
        with self._cv:
            self._closed = True
            self._cv.notify_all()

    def __len__(self) -> int:
        with self._cv:
            return len(self._q)
