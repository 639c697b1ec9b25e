"""Stop requests from signals: SIGINT (Ctrl-C) and SIGTERM become a flag the engine checks.

A signal handler must not stop the solver in the middle of a step (the state buffers would be
inconsistent), so :func:`stop_requests` installs handlers that only record the signal; the
engine polls :meth:`StopRequest.__call__` between chunks of steps, finishes cleanly, and the
run saves everything it computed. Exit codes follow the shell convention 128 + signal number:
130 for SIGINT, 143 for SIGTERM.
"""

from __future__ import annotations

import signal
import threading
from collections.abc import Iterator
from contextlib import contextmanager
from types import FrameType

SIGNALS = (signal.SIGINT, signal.SIGTERM)


class StopRequest:
    """Callable flag: true once SIGINT or SIGTERM arrived; ``signal_name`` says which."""

    def __init__(self) -> None:
        self.signum: int | None = None

    def __call__(self) -> bool:
        return self.signum is not None

    def handle(self, signum: int, frame: FrameType | None) -> None:
        if self.signum is None:  # the first signal decides (a second Ctrl-C changes nothing)
            self.signum = signum

    @property
    def signal_name(self) -> str | None:
        return None if self.signum is None else signal.Signals(self.signum).name

    @property
    def exit_code(self) -> int:
        """128 + the signal number (130 for SIGINT, 143 for SIGTERM); 0 when none arrived."""
        return 0 if self.signum is None else 128 + self.signum


@contextmanager
def stop_requests() -> Iterator[StopRequest]:
    """Within the block, SIGINT and SIGTERM set the yielded flag instead of interrupting.

    Outside the main thread signals cannot be handled: the flag then stays false and Python's
    own behaviour (KeyboardInterrupt, which the engine also handles) is unchanged.
    """
    request = StopRequest()
    if threading.current_thread() is not threading.main_thread():
        yield request
        return
    previous = {s: signal.getsignal(s) for s in SIGNALS}
    try:
        for s in SIGNALS:
            signal.signal(s, request.handle)
        yield request
    finally:
        for s, handler in previous.items():
            signal.signal(s, handler if handler is not None else signal.SIG_DFL)
