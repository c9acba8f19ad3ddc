"""Helpers that let ``sim`` keep the plant kernel busy on one core while the rest runs beside it.

* :func:`prefetched`: an iterator's items made ahead on a worker thread (the drive codes of the
  next chunks while the plant runs the current one);
* :class:`InOrder`: calls of one function done in order on a worker thread (the recording of
  each chunk while the plant runs the next);
* :func:`single_threaded_blas`: small dense algebra (the plant's 7x7 matrix exponentials) with
  one BLAS thread: OpenBLAS's thread hand-off on matrices this small costs 100-500x the
  arithmetic on a busy machine (scipy/scipy#9040, #17919); measured here 15 ms against 0.03 ms
  per expm.
"""

from __future__ import annotations

import queue
import threading
from contextlib import contextmanager
from typing import Callable, Iterable, Iterator, TypeVar

T = TypeVar("T")

_DONE = object()


def prefetched(items: Iterable[T], depth: int = 2) -> Iterator[T]:
    """The items of ``items`` in order, made on a worker thread at most ``depth`` ahead.

    An exception raised making an item is raised here, at that item. Leaving the loop early
    (break, an exception, ``close()``) stops the worker after the item it is making."""
    q: "queue.Queue" = queue.Queue(maxsize=depth)
    stop = threading.Event()

    def work() -> None:
        try:
            for item in items:
                while not stop.is_set():
                    try:
                        q.put((item, None), timeout=0.1)
                        break
                    except queue.Full:
                        continue
                if stop.is_set():
                    return
            q.put((_DONE, None))
        except BaseException as exc:  # handed to the consumer
            q.put((_DONE, exc))

    thread = threading.Thread(target=work, name="prefetch", daemon=True)
    thread.start()
    try:
        while True:
            item, exc = q.get()
            if item is _DONE:
                if exc is not None:
                    raise exc
                return
            yield item
    finally:
        stop.set()
        while thread.is_alive():  # let a worker blocked on a full queue see the stop
            try:
                q.get_nowait()
            except queue.Empty:
                pass
            thread.join(timeout=0.05)


class InOrder:
    """``fn(*args)`` for each :meth:`put`, in order, on one worker thread; at most ``depth``
    calls wait (memory bounded by what they hold).

    The first error ``fn`` raises is raised again by the next :meth:`put` or by :meth:`close`;
    the calls put after it are dropped. :meth:`close` waits until every call put before it is
    done, so on any error or Ctrl-C of the caller what was handed over is not lost."""

    def __init__(self, fn: Callable[..., object], depth: int = 4, name: str = "in-order"):
        self._fn = fn
        self._q: "queue.Queue" = queue.Queue(maxsize=depth)
        self._error: BaseException | None = None
        self._thread = threading.Thread(target=self._work, name=name, daemon=True)
        self._thread.start()

    def _work(self) -> None:
        while True:
            args = self._q.get()
            if args is None:
                return
            if self._error is None:
                try:
                    self._fn(*args)
                except BaseException as exc:  # handed to the caller by put/close
                    self._error = exc

    def put(self, *args: object) -> None:
        if self._error is not None:
            raise self._error
        self._q.put(args)

    def close(self) -> None:
        """Wait until every call put is done; raise the first error of one, if any."""
        if self._thread.is_alive():
            self._q.put(None)
            self._thread.join()
        if self._error is not None:
            raise self._error


_controller = None


@contextmanager
def single_threaded_blas() -> Iterator[None]:
    """Inside: BLAS (OpenBLAS, MKL ...) limited to one thread, restored on leaving."""
    global _controller
    if _controller is None:
        import scipy.linalg  # noqa: F401  (loads scipy's own OpenBLAS, which must be seen to be limited)
        from threadpoolctl import ThreadpoolController  # ~1 ms to inspect the loaded libraries, once

        _controller = ThreadpoolController()
    with _controller.limit(limits=1, user_api="blas"):
        yield
