"""The safety watchdog: on an IMU stall, a servo fault or Ctrl-C, release tendons, stop the base.

`trip(reason)` may be called from any thread or a signal handler: it only records the reason and
sets an event. The watchdog's own thread then runs the safe-stop actions once (release the
tendons, stop the base), so that they never run inside a signal handler interrupting a half-sent
servo packet. The thread also polls the IMU reader for stalls and read errors.
"""

from __future__ import annotations

import logging
import signal
import threading
from collections.abc import Callable

log = logging.getLogger("jaxiil.deploy.watchdog")


class Watchdog:
    """Trips once, then runs the safe-stop actions in its thread.

    Args:
      actions: called in order, once, on the first trip; each must not raise (failures logged).
      checks: called every `period_s` seconds; each returns a reason to trip, or None.
      period_s: polling period.
    """

    def __init__(
        self,
        actions: list[Callable[[], object]],
        checks: list[Callable[[], str | None]] = (),
        period_s: float = 0.05,
    ):
        self.actions = list(actions)
        self.checks = list(checks)
        self.period_s = period_s
        self.reason: str | None = None
        self.tripped = threading.Event()
        self.safe = threading.Event()  # set once the safe-stop actions have run
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._old_sigint = None

    def trip(self, reason: str) -> None:
        """Records the first reason and wakes the watchdog thread (signal-safe)."""
        if self.reason is None:
            self.reason = reason
        self.tripped.set()

    def _sigint(self, signum, frame) -> None:
        self.trip("interrupted (Ctrl-C)")

    def start(self) -> Watchdog:
        """Starts polling; installs the Ctrl-C handler when called from the main thread."""
        if threading.current_thread() is threading.main_thread():
            self._old_sigint = signal.signal(signal.SIGINT, self._sigint)
        self._thread = threading.Thread(target=self._run, name="watchdog", daemon=True)
        self._thread.start()
        return self

    def _run(self) -> None:
        while not self._stop.is_set():
            if self.tripped.wait(self.period_s):
                break
            for check in self.checks:
                try:
                    reason = check()
                except Exception as err:  # noqa: BLE001 - a broken check is itself a reason
                    reason = f"watchdog check failed: {err}"
                if reason:
                    self.trip(reason)
                    break
        if self.tripped.is_set():
            self.run_actions()

    def run_actions(self) -> None:
        """Runs the safe-stop actions once (any thread); later calls return at once."""
        with self._lock:
            if self.safe.is_set():
                return
            log.error("watchdog: %s: releasing the tendons and stopping the base", self.reason)
            for action in self.actions:
                try:
                    action()
                except Exception as err:  # noqa: BLE001 - the other actions must still run
                    log.error("watchdog: safe-stop action failed: %s", err)
            self.safe.set()

    def stop(self) -> None:
        """Stops the thread (without tripping) and restores the Ctrl-C handler."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=5.0)
            self._thread = None
        if self._old_sigint is not None:
            signal.signal(signal.SIGINT, self._old_sigint)
            self._old_sigint = None

    def __enter__(self) -> Watchdog:
        return self.start()

    def __exit__(self, *exc) -> None:
        self.stop()
