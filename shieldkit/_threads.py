"""Thread limits for small dense algebra, set per call and restored after.

On a 2-core machine a 1024-row forward pass of a 4-190-1 network takes about 0.2 ms with
one BLAS thread and several ms with two (thread start-up and contention dominate such
small matrices). shieldkit therefore runs its own small matrix work single-threaded,
inside a context that restores the caller's settings, and never changes them globally.
"""

from __future__ import annotations

import contextlib
from collections.abc import Iterator

from threadpoolctl import ThreadpoolController


@contextlib.contextmanager
def torch_threads(n: int) -> Iterator[None]:
    """Run the block with ``torch.set_num_threads(n)``, restoring the previous value."""
    import torch  # only training needs torch; importing it costs about 1.5 s

    previous = torch.get_num_threads()
    if previous == n:
        yield
        return
    torch.set_num_threads(n)
    try:
        yield
    finally:
        torch.set_num_threads(previous)


_controller: ThreadpoolController | None = None


def blas_single_thread() -> contextlib.AbstractContextManager:
    """A context limiting numpy's BLAS to one thread (threadpoolctl), restored on exit.

    The controller is created once: a fresh ``threadpool_limits`` scans the loaded
    libraries and costs about 1.5 ms, ``controller.limit`` about 12 µs (measured here).
    """
    global _controller
    if _controller is None:
        _controller = ThreadpoolController()
    return _controller.limit(limits=1, user_api="blas")
