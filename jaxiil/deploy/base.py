"""The arm's base: the rigid manipulator's end effector, moved in the horizontal plane.

The deploy loop gives the base one Cartesian target a control step (metres, in the trial frame:
origin at the base's pose when the trial starts, z up) and a stop when anything goes wrong. The
manipulator's own Cartesian controller (paper: a PID at 100 Hz, tracked at 1 kHz) is outside this
program; an adapter carries the targets to it:

- `DryRunBase` only records the targets (and logs them), for tests and dry runs;
- `UdpBase` sends each target as one JSON datagram to a bridge beside the manipulator's
  controller (docs/deploy.md gives the messages).

`BaseCommand` turns the policy's two base actions into the target: `velocity` mode integrates
`action * max_speed` over the control period, `position` mode maps [-1, 1] onto the workspace;
both clip to the workspace box.
"""

from __future__ import annotations

import json
import logging
import socket
import time
from dataclasses import dataclass
from typing import Protocol

import numpy as np

from ..errors import InputError
from .faults import HardwareFault

log = logging.getLogger("jaxiil.deploy.base")


class Base(Protocol):
    """What the deploy loop needs of the manipulator."""

    def open(self) -> None:
        """Connects to the manipulator."""

    def move_to(self, t: float, position: np.ndarray) -> None:
        """Sets the Cartesian target (3,) metres, trial frame, at trial time t seconds."""

    def stop(self) -> None:
        """Stops the motion where it is (safety). Must not raise, may be called from any thread."""

    def close(self) -> None:
        """Disconnects (idempotent)."""


@dataclass(frozen=True)
class Workspace:
    """The box the base may move in, metres, trial frame: (low, high) a coordinate."""

    x: tuple[float, float] = (-0.25, 0.25)
    y: tuple[float, float] = (-0.25, 0.25)
    z: tuple[float, float] = (0.0, 0.3)

    def __post_init__(self):
        for name in "xyz":
            lo, hi = getattr(self, name)
            if not lo <= 0.0 <= hi:
                raise InputError(f"base workspace {name}: [{lo}, {hi}] must contain 0 (the start)")

    def clip(self, p: np.ndarray) -> np.ndarray:
        lo = np.array([self.x[0], self.y[0], self.z[0]])
        hi = np.array([self.x[1], self.y[1], self.z[1]])
        return np.clip(p, lo, hi)


class BaseCommand:
    """Policy base actions (2,) in [-1, 1] -> base targets (3,), metres.

    Args:
      mode: `velocity` (action scales max_speed) or `position` (action scales the workspace).
      max_speed: m/s at action ±1 (velocity mode).
      workspace: the clipping box.
    """

    def __init__(self, mode: str, max_speed: float, workspace: Workspace):
        if mode not in ("velocity", "position"):
            raise InputError(f"base mode {mode!r} is not 'velocity' or 'position'")
        self.mode, self.max_speed, self.workspace = mode, float(max_speed), workspace
        self.position = np.zeros(3)

    def update(self, action_xy: np.ndarray, period_s: float) -> np.ndarray:
        """The next target (3,) after one control step of `period_s` seconds."""
        a = np.clip(np.nan_to_num(np.asarray(action_xy, float)), -1.0, 1.0)
        p = self.position.copy()
        if self.mode == "velocity":
            p[:2] += a * self.max_speed * period_s
        else:
            half = np.where(
                a >= 0,
                [self.workspace.x[1], self.workspace.y[1]],
                [-self.workspace.x[0], -self.workspace.y[0]],
            )
            p[:2] = a * half
        self.position = self.workspace.clip(p)
        return self.position.copy()


class DryRunBase:
    """Records every target and stop, moves nothing.

    Attributes:
      targets: list of (t, (3,) position). stops: number of stops.
    """

    def __init__(self):
        self.targets: list[tuple[float, np.ndarray]] = []
        self.stops = 0

    def open(self) -> None:
        log.info("dry-run base: no manipulator is moved")

    def move_to(self, t: float, position: np.ndarray) -> None:
        self.targets.append((float(t), np.asarray(position, float).copy()))
        log.debug("dry-run base target t=%.2f %s", t, np.round(position, 4).tolist())

    def stop(self) -> None:
        self.stops += 1
        log.info("dry-run base: stop")

    def close(self) -> None:
        pass


class UdpBase:
    """Sends targets to a manipulator bridge as JSON datagrams (docs/deploy.md).

    Messages (one a datagram, UTF-8 JSON):
      `{"type": "target", "seq": n, "t": s, "position": [x, y, z]}`: the Cartesian target, metres;
      `{"type": "stop", "seq": n}`: stop where you are (sent three times: UDP may drop one);
      `{"type": "hello", "seq": 0}` at open.

    Args:
      host, port: the bridge's address.
    """

    def __init__(self, host: str, port: int, clock=time.monotonic):
        self.addr = (host, int(port))
        self.clock = clock
        self.seq = 0
        self._sock: socket.socket | None = None

    def _send(self, msg: dict) -> None:
        if self._sock is None:
            raise HardwareFault("UDP base: not open")
        msg = {**msg, "seq": self.seq}
        self.seq += 1
        try:
            self._sock.sendto(json.dumps(msg).encode(), self.addr)
        except OSError as err:
            where = f"{self.addr[0]}:{self.addr[1]}"
            raise HardwareFault(f"UDP base {where}: send failed ({err})") from None

    def open(self) -> None:
        try:
            self._sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        except OSError as err:
            raise HardwareFault(f"UDP base: cannot open a socket ({err})") from None
        self._send({"type": "hello"})

    def move_to(self, t: float, position: np.ndarray) -> None:
        self._send(
            {"type": "target", "t": round(float(t), 6), "position": [float(v) for v in position]}
        )

    def stop(self) -> None:
        for _ in range(3):
            try:
                self._send({"type": "stop"})
            except HardwareFault as err:
                log.error("%s", err)
                return

    def close(self) -> None:
        if self._sock is not None:
            self._sock.close()
            self._sock = None


def make_base(adapter: str, host: str = "127.0.0.1", port: int = 9870) -> Base:
    """The adapter named in the config: `dry-run` or `udp`."""
    if adapter == "dry-run":
        return DryRunBase()
    if adapter == "udp":
        return UdpBase(host, port)
    raise InputError(f"base adapter {adapter!r} is not 'dry-run' or 'udp'")
