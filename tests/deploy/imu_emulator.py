"""An emulated IMU board: frames of jaxiil.deploy.imu's format written into a pseudo-terminal.

The reader under test opens `emulator.port` with the real pyserial, as it would the board's USB
serial device.
"""

from __future__ import annotations

import errno
import fcntl
import os
import threading
import time
import tty
from collections.abc import Callable

import numpy as np

from jaxiil.deploy.imu import encode_frame

G = 9.81


def hanging_still(t: float, n: int = 4):
    """Motion model of an arm hanging still, every IMU tilted a little differently.

    Returns:
      accel (n, 3) m/s², gyro (n, 3) rad/s, with a constant gyro bias per sensor.
    """
    tilts = np.linspace(0.0, 0.3, n)
    accel = np.stack([[0.0, G * np.sin(a), G * np.cos(a)] for a in tilts])
    gyro = np.tile([0.01, -0.02, 0.005], (n, 1))  # a bias the calibration must remove
    return accel, gyro


class ImuEmulator:
    """A pty whose far end streams IMU frames.

    Args:
      motion: t (s) -> (accel (4, 3), gyro (4, 3)); default `hanging_still`.
      rate_hz: frames per second per sensor.
    """

    def __init__(self, motion: Callable = hanging_still, rate_hz: float = 38.0, n: int = 4):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)  # no echo, no line discipline: bytes pass unchanged
        # a full pty buffer (reader gone) must drop frames, not block the emulator's thread
        fl = fcntl.fcntl(self.master, fcntl.F_GETFL)
        fcntl.fcntl(self.master, fcntl.F_SETFL, fl | os.O_NONBLOCK)
        self.port = os.ttyname(self.slave)
        self.motion, self.rate_hz, self.n = motion, rate_hz, n
        self.stamp_us = 1000
        self.sent = 0
        self._streaming = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self.closed = False

    def write(self, data: bytes) -> None:
        """Writes raw bytes to the reader's side (dropped if the pty is full)."""
        try:
            os.write(self.master, data)
        except OSError as err:
            if err.errno not in (errno.EAGAIN, errno.EIO):
                raise

    def frames(self, t: float) -> bytes:
        """One round of frames (every sensor) for time t, advancing the board clock."""
        accel, gyro = self.motion(t)
        out = b"".join(encode_frame(s, self.stamp_us, accel[s], gyro[s]) for s in range(self.n))
        self.stamp_us = (self.stamp_us + int(round(1e6 / self.rate_hz))) & 0xFFFFFFFF
        return out

    def start(self) -> ImuEmulator:
        """Streams rounds of frames at `rate_hz` in a thread, board time from 0."""
        self._streaming.set()
        self._thread = threading.Thread(target=self._run, name="imu-emulator", daemon=True)
        self._thread.start()
        return self

    def pause(self) -> None:
        """Stops sending (a stalled stream) until `resume`."""
        self._streaming.clear()

    def resume(self) -> None:
        self._streaming.set()

    def _run(self) -> None:
        period = 1.0 / self.rate_hz
        k = 0
        t0 = time.monotonic()
        while not self._stop.is_set():
            if self._streaming.is_set():
                self.write(self.frames(k * period))
                self.sent += 1
                k += 1
                # the next tick of the board's clock, not a fixed period after this write
                delay = max(0.0, t0 + k * period - time.monotonic())
            else:
                t0 = time.monotonic() - k * period
                delay = period
            self._stop.wait(delay)

    def close(self) -> None:
        """Stops the thread and closes both ends of the pty (idempotent)."""
        self._stop.set()
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if not self.closed:
            os.close(self.master)
            os.close(self.slave)
            self.closed = True

    def __enter__(self) -> ImuEmulator:
        return self

    def __exit__(self, *exc) -> None:
        self.close()
