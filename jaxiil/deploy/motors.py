"""The two tendon servos: DYNAMIXEL (protocol 2.0, position mode) through dynamixel-sdk.

A tendon command in [-1, 1] becomes a position target by a fixed scaling,
`ticks = center + command * ticks_per_unit`, clipped to the servo's position limits (which are
also written to its EEPROM so that the servo itself refuses to go further). Between policy updates
the targets are interpolated linearly (`TargetInterpolator`) and sent with one sync write at the
send rate (paper: 5 Hz). Each send is followed by a read-back of present load (or current),
velocity and position; the status packet's alert bit makes the reader fetch the hardware-error
register. A servo that fails to answer `max_missed` times in a row, reports a hardware error, or
exceeds the effort limit several reads in a row raises a `HardwareFault`.
"""

from __future__ import annotations

import threading
import time
from dataclasses import dataclass

import numpy as np

from ..errors import InputError
from .faults import HardwareFault

# control table of protocol 2.0 MX-series (and X-series) servos: address, size in bytes
ADDR_MODEL = (0, 2)
ADDR_OPERATING_MODE = (11, 1)
ADDR_CURRENT_LIMIT = (38, 2)
ADDR_MAX_POSITION = (48, 4)
ADDR_MIN_POSITION = (52, 4)
ADDR_TORQUE_ENABLE = (64, 1)
ADDR_HARDWARE_ERROR = (70, 1)
ADDR_GOAL_POSITION = (116, 4)
# present load (MX-28) or current (MX-64/106, X), velocity, position: one contiguous block
ADDR_PRESENT_BLOCK = (126, 10)
POSITION_MODE = 3
ERRBIT_ALERT = 0x80

# model number -> (name, does it sense current (True) or only load (False), effort unit)
MODELS = {
    30: ("MX-28(2.0)", False, "0.1 % of max torque"),
    311: ("MX-64(2.0)", True, "3.36 mA"),
    321: ("MX-106(2.0)", True, "3.36 mA"),
    1020: ("XM430-W350", True, "2.69 mA"),
}

HARDWARE_ERROR_BITS = {
    0: "input voltage",
    2: "overheating",
    3: "motor encoder",
    4: "electrical shock",
    5: "overload",
}


def describe_hardware_error(status: int) -> str:
    """The names of the set bits of a Hardware Error Status register value."""
    names = [name for bit, name in HARDWARE_ERROR_BITS.items() if status & (1 << bit)]
    return ", ".join(names) or f"unknown bits 0x{status:02x}"


def _signed(value: int, size: int) -> int:
    bits = 8 * size
    return value - (1 << bits) if value & (1 << (bits - 1)) else value


@dataclass(frozen=True)
class ServoConfig:
    """One tendon servo.

    Attributes:
      id: DYNAMIXEL id on the bus.
      center: position (ticks) at tendon command 0.
      ticks_per_unit: ticks added at command +1 (signed: the sign sets the winding direction).
      min_position, max_position: position limits, ticks (written to the servo's EEPROM).
    """

    id: int
    center: int
    ticks_per_unit: float
    min_position: int
    max_position: int

    def __post_init__(self):
        if not 0 <= self.id <= 252:
            raise InputError(f"servo id {self.id} is outside 0..252")
        if not self.min_position <= self.center <= self.max_position:
            raise InputError(
                f"servo {self.id}: center {self.center} outside its limits "
                f"[{self.min_position}, {self.max_position}]"
            )


@dataclass(frozen=True)
class MotorsConfig:
    """The tendon servos' bus.

    Attributes:
      port: serial device of the U2D2 (or other) adapter.
      baudrate: bus baud rate.
      servos: the two tendon servos, tendon 1 first.
      send_hz: target send rate (paper: 5 Hz).
      effort_limit: |present load or current| above which a read counts as over the limit, in the
        model's unit (MODELS); also written as the Current Limit where the model has one.
      effort_reads: consecutive over-limit reads that trip the watchdog.
      packet_timeout_ms: wait for a status packet before a read counts as missed.
      max_missed: consecutive missed status packets after which a servo is declared gone.
    """

    port: str
    baudrate: int
    servos: tuple[ServoConfig, ...]
    send_hz: float = 5.0
    effort_limit: int = 800
    effort_reads: int = 3
    packet_timeout_ms: float = 34.0
    max_missed: int = 3


@dataclass
class ReadBack:
    """One read-back of all servos (arrays of shape (n_servos,)).

    Attributes:
      position: present position, ticks. effort: present load or current (model unit).
      velocity: present velocity (0.229 rpm units). hardware_error: register value (0 = fine).
      ok: whether the servo answered.
    """

    position: np.ndarray
    effort: np.ndarray
    velocity: np.ndarray
    hardware_error: np.ndarray
    ok: np.ndarray


class TargetInterpolator:
    """Linear interpolation of position targets between policy updates.

    After `set(t, target)` the output moves from where it was at t to `target` over `period_s`
    seconds, then holds. The first `set` jumps.
    """

    def __init__(self, period_s: float):
        if not period_s > 0:
            raise InputError(f"interpolation period must be > 0, got {period_s}")
        self.period_s = float(period_s)
        self._t0 = 0.0
        self._from: np.ndarray | None = None
        self._to: np.ndarray | None = None

    def set(self, t: float, target: np.ndarray) -> None:
        target = np.asarray(target, float)
        self._from = target.copy() if self._to is None else self.at(t)
        self._to, self._t0 = target, float(t)

    def at(self, t: float) -> np.ndarray:
        """(n,) the interpolated target at time t (seconds, the clock of `set`)."""
        if self._to is None:
            raise RuntimeError("TargetInterpolator.at before any set")
        frac = min(max((t - self._t0) / self.period_s, 0.0), 1.0)
        return self._from + (self._to - self._from) * frac


class _PortHandler:
    """Makes the SDK's PortHandler wait a configured time for status packets.

    The SDK waits 2 x 16 ms (the FTDI latency timer) + 2 ms; a slower adapter, or a test peer on a
    shared CPU, needs a longer wait that the SDK cannot be told. Built lazily so that importing
    this module does not need dynamixel-sdk.
    """

    @staticmethod
    def make(port: str, timeout_ms: float):
        from dynamixel_sdk import PortHandler

        class TimedPortHandler(PortHandler):
            def setPacketTimeout(self, packet_length):  # noqa: N802 - the SDK's name
                self.packet_start_time = self.getCurrentTime()
                self.packet_timeout = self.tx_time_per_byte * packet_length + timeout_ms

        return TimedPortHandler(port)


class TendonMotors:
    """The tendon servos: open (ping, configure, torque on), send targets, read back, release."""

    def __init__(self, cfg: MotorsConfig, clock=time.monotonic):
        if len(cfg.servos) < 1:
            raise InputError("motors: no servo configured")
        self.cfg = cfg
        self.clock = clock
        self.models: dict[int, int] = {}
        self.missed = np.zeros(len(cfg.servos), int)
        self.over_effort = np.zeros(len(cfg.servos), int)
        self.torque_on = False
        # the watchdog releases the tendons from its own thread: one transaction at a time
        self.lock = threading.RLock()
        self._port = None
        self._packet = None
        self._last_target: np.ndarray | None = None

    # bus primitives -------------------------------------------------------------------------

    def _check(self, sid: int, result: int, error: int, what: str) -> None:
        from dynamixel_sdk import COMM_SUCCESS

        if result != COMM_SUCCESS:
            raise HardwareFault(
                f"servo {sid}: {what} failed ({self._packet.getTxRxResult(result).strip()})"
            )
        if error & ~ERRBIT_ALERT:
            raise HardwareFault(
                f"servo {sid}: {what} refused ({self._packet.getRxPacketError(error).strip()})"
            )

    def _read(self, sid: int, addr: tuple[int, int], what: str) -> int:
        reader = {1: "read1ByteTxRx", 2: "read2ByteTxRx", 4: "read4ByteTxRx"}[addr[1]]
        value, result, error = getattr(self._packet, reader)(self._port, sid, addr[0])
        self._check(sid, result, error, what)
        return value

    def _write(self, sid: int, addr: tuple[int, int], value: int, what: str) -> None:
        writer = {1: "write1ByteTxRx", 2: "write2ByteTxRx", 4: "write4ByteTxRx"}[addr[1]]
        result, error = getattr(self._packet, writer)(self._port, sid, addr[0], int(value))
        self._check(sid, result, error, what)

    # lifecycle --------------------------------------------------------------------------------

    def open(self) -> TendonMotors:
        """Opens the bus, checks every servo, writes its limits and mode, and enables torque.

        Raises:
          HardwareFault: the port does not open, a servo does not answer or refuses a setting.
        """
        from dynamixel_sdk import COMM_SUCCESS, PacketHandler

        self._port = _PortHandler.make(self.cfg.port, self.cfg.packet_timeout_ms)
        self._packet = PacketHandler(2.0)
        try:
            opened = self._port.openPort()
        except Exception as err:  # noqa: BLE001 - pyserial raises several types here
            raise HardwareFault(f"servo port {self.cfg.port}: cannot open ({err})") from None
        if not opened or not self._port.setBaudRate(self.cfg.baudrate):
            raise HardwareFault(
                f"servo port {self.cfg.port}: baud rate {self.cfg.baudrate} refused"
            )
        for servo in self.cfg.servos:
            model, result, error = self._packet.ping(self._port, servo.id)
            if result != COMM_SUCCESS:
                raise HardwareFault(
                    f"servo {servo.id}: no answer to ping on {self.cfg.port} "
                    f"at {self.cfg.baudrate} baud (wrong id, baud rate or power?)"
                )
            if model not in MODELS:
                raise HardwareFault(f"servo {servo.id}: unknown model number {model}")
            self.models[servo.id] = model
            self._configure(servo, model)
        self.torque_on = True
        return self

    def _configure(self, servo: ServoConfig, model: int) -> None:
        # EEPROM settings (mode, limits) are only writable with torque off
        self._write(servo.id, ADDR_TORQUE_ENABLE, 0, "torque off")
        hw = self._read(servo.id, ADDR_HARDWARE_ERROR, "read hardware error")
        if hw:
            raise HardwareFault(
                f"servo {servo.id}: hardware error at start ({describe_hardware_error(hw)}); "
                "power-cycle or reboot it"
            )
        if self._read(servo.id, ADDR_OPERATING_MODE, "read operating mode") != POSITION_MODE:
            self._write(servo.id, ADDR_OPERATING_MODE, POSITION_MODE, "set position mode")
        # compare first: EEPROM cells wear, so write only what differs
        for addr, value, name in (
            (ADDR_MIN_POSITION, servo.min_position, "min position limit"),
            (ADDR_MAX_POSITION, servo.max_position, "max position limit"),
        ):
            if _signed(self._read(servo.id, addr, f"read {name}"), 4) != value:
                self._write(servo.id, addr, value & 0xFFFFFFFF, f"write {name}")
        if MODELS[model][1]:
            self._write(servo.id, ADDR_CURRENT_LIMIT, self.cfg.effort_limit, "write current limit")
        self._write(servo.id, ADDR_TORQUE_ENABLE, 1, "torque on")

    def release(self) -> list[str]:
        """Disables torque on every servo (the tendons go slack). Never raises.

        Returns:
          One message a servo that did not confirm (empty when all did).
        """
        problems = []
        with self.lock:
            if self._packet is None:
                return problems
            for servo in self.cfg.servos:
                try:
                    self._write(servo.id, ADDR_TORQUE_ENABLE, 0, "torque off")
                except HardwareFault as err:
                    problems.append(str(err))
            self.torque_on = False
        return problems

    def close(self) -> list[str]:
        """Releases the tendons and closes the port (idempotent). Never raises."""
        with self.lock:
            problems = self.release()
            if self._port is not None:
                try:
                    self._port.closePort()
                except Exception:  # noqa: BLE001 - closing a broken port must not hide the cause
                    pass
                self._port, self._packet = None, None
        return problems

    def __enter__(self) -> TendonMotors:
        return self.open()

    def __exit__(self, *exc) -> None:
        self.close()

    # control ----------------------------------------------------------------------------------

    def command_to_ticks(self, command: np.ndarray) -> np.ndarray:
        """Tendon commands (n,) in [-1, 1] -> position targets (n,) ticks, clipped to the limits."""
        command = np.clip(np.nan_to_num(np.asarray(command, float)), -1.0, 1.0)
        out = np.empty(len(self.cfg.servos), np.int64)
        for i, s in enumerate(self.cfg.servos):
            ticks = s.center + command[i] * s.ticks_per_unit
            out[i] = int(round(min(max(ticks, s.min_position), s.max_position)))
        return out

    @property
    def last_target(self) -> np.ndarray | None:
        """(n,) the last goal positions sent, ticks, or None."""
        return self._last_target

    def send(self, ticks: np.ndarray) -> None:
        """Sends goal positions (n,) ticks to all servos in one sync write (no status packets)."""
        from dynamixel_sdk import COMM_SUCCESS, GroupSyncWrite

        group = GroupSyncWrite(self._port, self._packet, *ADDR_GOAL_POSITION)
        sent = []
        for s, value in zip(self.cfg.servos, ticks, strict=True):
            value = int(min(max(int(value), s.min_position), s.max_position))
            sent.append(value)
            group.addParam(s.id, list((value & 0xFFFFFFFF).to_bytes(4, "little")))
        with self.lock:
            if self._packet is None or not self.torque_on:
                return  # released by the watchdog: no more targets
            result = group.txPacket()
        if result != COMM_SUCCESS:
            raise HardwareFault(f"servos: sync write of goal positions failed ({result})")
        self._last_target = np.asarray(sent, np.int64)

    def read_back(self) -> ReadBack:
        """Reads present position, velocity, effort and errors of every servo.

        A missed status packet is counted, not raised; `check()` turns persistent faults into a
        `HardwareFault`.
        """
        n = len(self.cfg.servos)
        rb = ReadBack(
            np.zeros(n, np.int64),
            np.zeros(n, np.int64),
            np.zeros(n, np.int64),
            np.zeros(n, np.int64),
            np.zeros(n, bool),
        )
        with self.lock:
            for i, s in enumerate(self.cfg.servos):
                self._read_one(i, s, rb)
        self.last = rb
        return rb

    def _read_one(self, i: int, s: ServoConfig, rb: ReadBack) -> None:
        from dynamixel_sdk import COMM_SUCCESS

        if self._packet is None:
            return
        data, result, error = self._packet.readTxRx(self._port, s.id, *ADDR_PRESENT_BLOCK)
        if result != COMM_SUCCESS or len(data) != ADDR_PRESENT_BLOCK[1]:
            self.missed[i] += 1
            return
        self.missed[i] = 0
        rb.ok[i] = True
        raw = bytes(data)
        rb.effort[i] = int.from_bytes(raw[0:2], "little", signed=True)
        rb.velocity[i] = int.from_bytes(raw[2:6], "little", signed=True)
        rb.position[i] = int.from_bytes(raw[6:10], "little", signed=True)
        if error & ERRBIT_ALERT:
            hw, res, _ = self._packet.read1ByteTxRx(self._port, s.id, ADDR_HARDWARE_ERROR[0])
            rb.hardware_error[i] = hw if res == COMM_SUCCESS else 0xFF
        over = abs(rb.effort[i]) > self.cfg.effort_limit
        self.over_effort[i] = self.over_effort[i] + 1 if over else 0

    def check(self, rb: ReadBack) -> str | None:
        """The first persistent fault in a read-back, as a sentence, or None."""
        for i, s in enumerate(self.cfg.servos):
            if self.missed[i] >= self.cfg.max_missed:
                return f"servo {s.id}: no answer to {self.missed[i]} reads in a row"
            if rb.hardware_error[i]:
                return (
                    f"servo {s.id}: hardware error "
                    f"({describe_hardware_error(int(rb.hardware_error[i]))})"
                )
            if self.over_effort[i] >= self.cfg.effort_reads:
                unit = MODELS.get(self.models.get(s.id, 30), MODELS[30])[2]
                return (
                    f"servo {s.id}: effort {rb.effort[i]} over the limit {self.cfg.effort_limit} "
                    f"(x {unit}) for {self.over_effort[i]} reads"
                )
        return None
