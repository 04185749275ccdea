"""An emulated DYNAMIXEL bus (protocol 2.0) on a pseudo-terminal, for the real dynamixel-sdk.

Written from the protocol's description (instruction and status packets, byte stuffing,
CRC-16 with polynomial 0x8005), not from the SDK's code: the CRC here is bit by bit, the SDK's by
table, so a mismatch in either shows up as a failed packet.
"""

from __future__ import annotations

import os
import select
import threading
import tty
from dataclasses import dataclass, field

HEADER = b"\xff\xff\xfd\x00"
BROADCAST = 0xFE
INST_PING, INST_READ, INST_WRITE, INST_SYNC_WRITE, INST_STATUS = 0x01, 0x02, 0x03, 0x83, 0x55
ERR_CRC, ERR_INSTRUCTION, ERR_ACCESS, ERR_ALERT = 0x03, 0x02, 0x07, 0x80
TORQUE_ENABLE, HW_ERROR, GOAL, PRESENT_LOAD, PRESENT_POS = 64, 70, 116, 126, 132


def crc16_dxl(data: bytes) -> int:
    """CRC-16 of protocol 2.0: polynomial 0x8005, initial value 0, no reflection (bitwise)."""
    crc = 0
    for byte in data:
        crc ^= byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x8005) if crc & 0x8000 else (crc << 1)
            crc &= 0xFFFF
    return crc


def stuff(body: bytes) -> bytes:
    """Byte stuffing: after every FF FF FD in the body, insert an extra FD."""
    out = bytearray()
    for b in body:
        out.append(b)
        if len(out) >= 3 and out[-3:] == b"\xff\xff\xfd":
            out.append(0xFD)
    return bytes(out)


def unstuff(body: bytes) -> bytes:
    out = bytearray()
    i = 0
    while i < len(body):
        out.append(body[i])
        if len(out) >= 3 and out[-3:] == b"\xff\xff\xfd" and body[i + 1 : i + 2] == b"\xfd":
            i += 1  # drop the stuffed FD
        i += 1
    return bytes(out)


def packet(dxl_id: int, instruction: int, params: bytes = b"") -> bytes:
    """A complete packet (header, id, length, instruction, stuffed params, CRC)."""
    body = stuff(bytes([instruction]) + params)
    head = HEADER + bytes([dxl_id]) + (len(body) + 2).to_bytes(2, "little")
    crc = crc16_dxl(head + body)
    return head + body + crc.to_bytes(2, "little")


@dataclass
class Servo:
    """One emulated MX-28 (protocol 2.0): a 147-byte control table and a little behaviour.

    Attributes:
      table: the control table. answering: False makes it silent (a dead or unplugged servo).
      load: the value reported as Present Load.
      writes: (address, data) of every write it accepted, in order.
    """

    dxl_id: int
    model: int = 30
    table: bytearray = field(default_factory=lambda: bytearray(147))
    answering: bool = True
    load: int = 0
    writes: list = field(default_factory=list)

    def __post_init__(self):
        self.table[0:2] = self.model.to_bytes(2, "little")
        self.table[6] = 41  # firmware version
        self.table[7] = self.dxl_id
        self.table[11] = 3  # position mode
        self.table[48:52] = (4095).to_bytes(4, "little")  # max position limit
        self.table[52:56] = (0).to_bytes(4, "little")  # min position limit
        self.set_present(2048)
        self.table[GOAL : GOAL + 4] = (2048).to_bytes(4, "little")

    def get(self, addr: int, size: int, signed: bool = False) -> int:
        return int.from_bytes(self.table[addr : addr + size], "little", signed=signed)

    def set_present(self, ticks: int) -> None:
        self.table[PRESENT_POS : PRESENT_POS + 4] = (ticks & 0xFFFFFFFF).to_bytes(4, "little")

    @property
    def error_byte(self) -> int:
        return ERR_ALERT if self.table[HW_ERROR] else 0

    def write(self, addr: int, data: bytes) -> int:
        """Applies a write; returns the status error field."""
        if addr + len(data) > len(self.table):
            return 0x04 | self.error_byte  # data range
        if addr < 64 and self.table[TORQUE_ENABLE] and addr != TORQUE_ENABLE:
            return ERR_ACCESS | self.error_byte  # EEPROM is locked while torque is on
        self.table[addr : addr + len(data)] = data
        self.writes.append((addr, bytes(data)))
        if addr == GOAL and self.table[TORQUE_ENABLE]:
            # a servo with no load reaches its goal between two reads at 5 Hz
            self.set_present(self.get(GOAL, 4, signed=True))
        return self.error_byte

    def read(self, addr: int, size: int) -> bytes:
        self.table[PRESENT_LOAD : PRESENT_LOAD + 2] = (self.load & 0xFFFF).to_bytes(2, "little")
        return bytes(self.table[addr : addr + size])


class DxlBus:
    """A pty whose far end is a bus of emulated servos, answered from a thread.

    Attributes:
      port: the pty device to give to dynamixel-sdk.
      servos: id -> Servo.
      bad_crc_packets: instruction packets received with a wrong CRC.
      sync_writes: list of {id: goal} of every sync write of goal positions.
    """

    def __init__(self, ids=(1, 2), model: int = 30):
        self.master, self.slave = os.openpty()
        tty.setraw(self.slave)
        self.port = os.ttyname(self.slave)
        self.servos = {i: Servo(i, model) for i in ids}
        self.bad_crc_packets = 0
        self.sync_writes: list[dict[int, int]] = []
        self.lock = threading.Condition()
        self._buf = bytearray()
        self._stop = threading.Event()
        self._wake_r, self._wake_w = os.pipe()
        self._thread = threading.Thread(target=self._run, name="dxl-emulator", daemon=True)
        self._thread.start()

    def close(self) -> None:
        """Stops the thread and closes the pty (idempotent)."""
        if self._stop.is_set():
            return
        self._stop.set()
        os.write(self._wake_w, b"x")
        self._thread.join(timeout=2.0)
        for fd in (self.master, self.slave, self._wake_r, self._wake_w):
            os.close(fd)

    def wait_sync_writes(self, n: int, timeout: float = 10.0) -> list[dict[int, int]]:
        """Waits until n sync writes of goal positions arrived (they get no status packet)."""
        with self.lock:
            if not self.lock.wait_for(lambda: len(self.sync_writes) >= n, timeout):
                raise TimeoutError(f"{len(self.sync_writes)} sync writes arrived, expected {n}")
            return list(self.sync_writes)

    def __enter__(self) -> DxlBus:
        return self

    def __exit__(self, *exc) -> None:
        self.close()

    def _run(self) -> None:
        while not self._stop.is_set():
            ready, _, _ = select.select([self.master, self._wake_r], [], [], 1.0)
            if self.master not in ready:
                continue
            try:
                self._buf += os.read(self.master, 4096)
            except OSError:
                return
            for pkt in self._packets():
                reply = self._handle(pkt)
                if reply:
                    os.write(self.master, reply)

    def _packets(self):
        """Complete instruction packets (id, instruction, params) from the buffer."""
        buf = self._buf
        while True:
            start = buf.find(HEADER)
            if start < 0:
                del buf[: max(0, len(buf) - 3)]
                return
            del buf[:start]
            if len(buf) < 7:
                return
            length = int.from_bytes(buf[5:7], "little")
            if len(buf) < 7 + length:
                return
            raw = bytes(buf[: 7 + length])
            del buf[: 7 + length]
            if crc16_dxl(raw[:-2]) != int.from_bytes(raw[-2:], "little"):
                self.bad_crc_packets += 1
                if raw[4] in self.servos and self.servos[raw[4]].answering:
                    yield raw[4], None, b""  # answered with a CRC error
                continue
            body = unstuff(raw[7:-2])
            yield raw[4], body[0], body[1:]

    def _status(self, servo: Servo, error: int, params: bytes = b"") -> bytes:
        return packet(servo.dxl_id, INST_STATUS, bytes([error]) + params)

    def _handle(self, pkt) -> bytes:
        dxl_id, inst, params = pkt
        with self.lock:
            if inst == INST_SYNC_WRITE and dxl_id == BROADCAST:
                addr = int.from_bytes(params[0:2], "little")
                size = int.from_bytes(params[2:4], "little")
                record = {}
                for k in range(4, len(params), size + 1):
                    sid, data = params[k], params[k + 1 : k + 1 + size]
                    if sid in self.servos and self.servos[sid].answering:
                        self.servos[sid].write(addr, data)
                        record[sid] = int.from_bytes(data, "little", signed=True)
                if addr == GOAL:
                    self.sync_writes.append(record)
                    self.lock.notify_all()
                return b""  # broadcast: no status packet
            servo = self.servos.get(dxl_id)
            if servo is None or not servo.answering:
                return b""
            if inst is None:
                return self._status(servo, ERR_CRC | servo.error_byte)
            if inst == INST_PING:
                return self._status(servo, servo.error_byte, servo.read(0, 2) + servo.read(6, 1))
            if inst == INST_READ:
                addr = int.from_bytes(params[0:2], "little")
                size = int.from_bytes(params[2:4], "little")
                return self._status(servo, servo.error_byte, servo.read(addr, size))
            if inst == INST_WRITE:
                addr = int.from_bytes(params[0:2], "little")
                return self._status(servo, servo.write(addr, params[2:]))
            return self._status(servo, ERR_INSTRUCTION | servo.error_byte)
