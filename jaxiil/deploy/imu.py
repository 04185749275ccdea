"""The four IMUs: their serial frame format, the reader thread, calibration and orientations.

Frame format, version 1 (docs/deploy.md): 33 bytes, little-endian, one sample of one sensor.

| offset | size | field |
| --- | --- | --- |
| 0 | 2 | sync bytes 0xA5 0x5A |
| 2 | 1 | sensor id, 0 (base) .. 3 (tip) |
| 3 | 4 | uint32 timestamp, microseconds of the IMU board's clock (wraps after 2^32 µs) |
| 7 | 12 | 3 x float32 accelerometer x, y, z, m/s² (specific force: +9.81 up at rest) |
| 19 | 12 | 3 x float32 gyroscope x, y, z, rad/s |
| 31 | 2 | uint16 CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF) of bytes 2..30 |

A frame is dropped and counted when its CRC fails (`crc`), its id is out of range (`bad_id`),
it holds a non-finite or out-of-range number (`bad_value`) or its timestamp is not after the
last accepted one of its sensor (`late`: a re-sent, reordered or stale frame). Bytes that are not
part of a frame are counted (`junk_bytes`). A sensor whose last frame is older than the stall
timeout (host clock) is stalled; one that has sent nothing yet gets the longer first-frame timeout
from the port's opening (a board that resets when its port opens, or a loaded host, is slow to
send its first frame, and that is no stall of a running stream).
"""

from __future__ import annotations

import math
import struct
import threading
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass

import numpy as np

from .faults import HardwareFault
from .madgwick import DEFAULT_BETA, Madgwick, orientation_from_gravity

SYNC = b"\xa5\x5a"
FRAME_LEN = 33
_BODY = struct.Struct("<BI6f")  # id, timestamp, accel xyz, gyro xyz: bytes 2..30
N_SENSORS = 4
# beyond the LSM6DSOX's full-scale ranges (16 g, 2000 deg/s): a decoding fault, not a reading
_MAX_ACCEL, _MAX_GYRO = 20 * 9.81, 40.0


def _crc_table() -> list[int]:
    table = []
    for byte in range(256):
        crc = byte << 8
        for _ in range(8):
            crc = ((crc << 1) ^ 0x1021) if crc & 0x8000 else (crc << 1)
        table.append(crc & 0xFFFF)
    return table


_CRC_TABLE = _crc_table()


def crc16(data: bytes) -> int:
    """CRC-16/CCITT-FALSE (poly 0x1021, init 0xFFFF, unreflected): crc16(b"123456789") = 0x29B1."""
    crc = 0xFFFF
    for b in data:
        crc = ((crc << 8) & 0xFFFF) ^ _CRC_TABLE[((crc >> 8) ^ b) & 0xFF]
    return crc


@dataclass(frozen=True)
class Frame:
    """One decoded sample.

    Attributes:
      sensor: 0 (base) .. 3 (tip).
      stamp_us: the board's uint32 timestamp, microseconds.
      accel: (3,) m/s². gyro: (3,) rad/s.
      host_t: host clock (time.monotonic) when the frame was decoded, seconds.
    """

    sensor: int
    stamp_us: int
    accel: tuple[float, float, float]
    gyro: tuple[float, float, float]
    host_t: float = 0.0


def encode_frame(sensor: int, stamp_us: int, accel, gyro) -> bytes:
    """The 33 bytes of one frame (the IMU board's side; used by emulators and tests)."""
    body = _BODY.pack(sensor, stamp_us & 0xFFFFFFFF, *map(float, accel), *map(float, gyro))
    return SYNC + body + struct.pack("<H", crc16(body))


@dataclass
class FrameStats:
    """Counts of the stream's frames, accepted and dropped by reason."""

    accepted: int = 0
    crc: int = 0
    bad_id: int = 0
    bad_value: int = 0
    late: int = 0
    junk_bytes: int = 0

    @property
    def dropped(self) -> int:
        return self.crc + self.bad_id + self.bad_value + self.late


class FrameParser:
    """Turns a byte stream into frames, resynchronising on the sync bytes after any fault."""

    def __init__(self, n_sensors: int = N_SENSORS):
        self.n_sensors = n_sensors
        self.stats = FrameStats()
        self._buf = bytearray()
        self._last_stamp: dict[int, int] = {}

    def feed(self, data: bytes, host_t: float = 0.0) -> Iterator[Frame]:
        """Appends bytes and yields every complete, valid frame now in the buffer."""
        self._buf += data
        buf = self._buf
        while True:
            start = buf.find(SYNC)
            if start < 0:
                # keep a trailing 0xA5: it may be the first half of the next sync
                keep = 1 if buf.endswith(SYNC[:1]) else 0
                self.stats.junk_bytes += len(buf) - keep
                del buf[: len(buf) - keep]
                return
            if start:
                self.stats.junk_bytes += start
                del buf[:start]
            if len(buf) < FRAME_LEN:
                return
            body = bytes(buf[2:31])
            if struct.unpack_from("<H", buf, 31)[0] != crc16(body):
                # a truncated frame swallows the next one's start: skip only the sync, so that
                # the search finds the next frame inside this window
                self.stats.crc += 1
                del buf[:1]
                continue
            del buf[:FRAME_LEN]
            frame = self._decode(body, host_t)
            if frame is not None:
                yield frame

    def _decode(self, body: bytes, host_t: float) -> Frame | None:
        sensor, stamp, *vals = _BODY.unpack(body)
        if sensor >= self.n_sensors:
            self.stats.bad_id += 1
            return None
        if (
            not all(math.isfinite(v) for v in vals)
            or max(map(abs, vals[:3])) > _MAX_ACCEL
            or max(map(abs, vals[3:])) > _MAX_GYRO
        ):
            self.stats.bad_value += 1
            return None
        last = self._last_stamp.get(sensor)
        # modular difference: the uint32 clock wraps; a "step" of over half the range is a
        # step backwards
        if last is not None and not 0 < (stamp - last) % (1 << 32) < (1 << 31):
            self.stats.late += 1
            return None
        self._last_stamp[sensor] = stamp
        self.stats.accepted += 1
        return Frame(sensor, stamp, tuple(vals[:3]), tuple(vals[3:]), host_t)


class ImuReader:
    """Reads frames from a serial port in a thread and hands each to `on_frame`.

    Args:
      port: serial device (e.g. /dev/ttyACM0).
      baudrate: the board's baud rate.
      n_sensors: number of IMUs (4).
      on_frame: called in the reader thread with each accepted `Frame`.
      clock: host clock, seconds (time.monotonic).
    """

    def __init__(
        self,
        port: str,
        baudrate: int = 115200,
        n_sensors: int = N_SENSORS,
        on_frame: Callable[[Frame], None] | None = None,
        clock: Callable[[], float] = time.monotonic,
    ):
        self.port, self.baudrate = port, baudrate
        self.parser = FrameParser(n_sensors)
        self.on_frame = on_frame
        self.clock = clock
        self.error: str | None = None
        self._last_host: dict[int, float] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._serial = None
        self.started_at: float | None = None

    def has_sent(self, sensor: int) -> bool:
        """Whether `sensor` has sent an accepted frame since the port opened."""
        with self._lock:
            return sensor in self._last_host

    @property
    def stats(self) -> FrameStats:
        return self.parser.stats

    def start(self) -> ImuReader:
        """Opens the port and starts the reader thread."""
        import serial  # pyserial: imported here so that parsing alone needs only numpy

        try:
            self._serial = serial.Serial(self.port, self.baudrate, timeout=0.05)
        except (serial.SerialException, OSError) as err:
            raise HardwareFault(f"IMU port {self.port}: cannot open ({err})") from None
        self.started_at = self.clock()
        self._thread = threading.Thread(target=self._run, name="imu-reader", daemon=True)
        self._thread.start()
        return self

    def stop(self) -> None:
        """Stops the thread and closes the port (idempotent)."""
        self._stop.set()
        if self._serial is not None:
            try:
                self._serial.cancel_read()
            except Exception:  # noqa: BLE001 - a closed or broken port has nothing to cancel
                pass
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if self._serial is not None:
            try:
                self._serial.close()
            except OSError:
                pass
            self._serial = None

    def __enter__(self) -> ImuReader:
        return self.start() if self._thread is None else self

    def __exit__(self, *exc) -> None:
        self.stop()

    def _run(self) -> None:
        import serial

        ser = self._serial
        while not self._stop.is_set():
            try:
                data = ser.read(max(1, ser.in_waiting))
            except (serial.SerialException, OSError, TypeError) as err:
                if not self._stop.is_set():
                    self.error = f"IMU port {self.port}: read failed ({err})"
                return
            if not data:
                continue
            now = self.clock()
            for frame in self.parser.feed(data, now):
                with self._lock:
                    self._last_host[frame.sensor] = now
                if self.on_frame is not None:
                    self.on_frame(frame)

    def stalled(
        self, timeout_s: float, now: float | None = None, first_frame_timeout_s: float | None = None
    ) -> list[int]:
        """Sensors with no accepted frame for `timeout_s` seconds.

        A sensor with no frame yet is stalled once `first_frame_timeout_s` (default `timeout_s`)
        has passed since the port opened.
        """
        now = self.clock() if now is None else now
        start = self.started_at if self.started_at is not None else now
        first = timeout_s if first_frame_timeout_s is None else first_frame_timeout_s
        with self._lock:
            return [
                s
                for s in range(self.parser.n_sensors)
                if (
                    now - self._last_host[s] > timeout_s
                    if s in self._last_host
                    else now - start > first
                )
            ]


@dataclass
class Calibration:
    """The stationary calibration of one sensor.

    Attributes:
      gyro_bias: (3,) rad/s, subtracted from every gyro sample.
      q0: (4,) initial orientation from gravity (zero yaw).
      n: samples used. accel_mean: (3,) m/s². gyro_std: rad/s (largest axis).
    """

    gyro_bias: np.ndarray
    q0: np.ndarray
    n: int
    accel_mean: np.ndarray
    gyro_std: float


def calibrate(
    frames: list[Frame],
    n_sensors: int = N_SENSORS,
    min_samples: int = 10,
    max_gyro_std: float = 0.05,
    gravity: float = 9.81,
    gravity_tol: float = 1.0,
) -> list[Calibration]:
    """Gyro bias and initial orientation of each sensor from samples taken at rest.

    Args:
      frames: frames collected while the arm hangs still.
      n_sensors: expected sensors.
      min_samples: fewest samples a sensor must have.
      max_gyro_std: rad/s; a larger spread means the arm moved during calibration.
      gravity, gravity_tol: m/s²; the mean accelerometer norm must be within tol of gravity.

    Returns:
      One `Calibration` a sensor.

    Raises:
      HardwareFault: a sensor with too few samples, that moved, or that does not read gravity.
    """
    out = []
    for s in range(n_sensors):
        own = [f for f in frames if f.sensor == s]
        if len(own) < min_samples:
            raise HardwareFault(
                f"IMU calibration: sensor {s} sent {len(own)} frames, needs {min_samples}"
            )
        acc = np.array([f.accel for f in own])
        gyr = np.array([f.gyro for f in own])
        gyro_std = float(gyr.std(axis=0).max())
        if gyro_std > max_gyro_std:
            raise HardwareFault(
                f"IMU calibration: sensor {s} moved (gyro std {gyro_std:.3f} rad/s > "
                f"{max_gyro_std}); keep the arm still"
            )
        a_mean = acc.mean(axis=0)
        if abs(np.linalg.norm(a_mean) - gravity) > gravity_tol:
            raise HardwareFault(
                f"IMU calibration: sensor {s} reads |a| = {np.linalg.norm(a_mean):.2f} m/s², "
                f"expected {gravity} ± {gravity_tol} (units or scale wrong?)"
            )
        out.append(
            Calibration(
                gyr.mean(axis=0), orientation_from_gravity(a_mean), len(own), a_mean, gyro_std
            )
        )
    return out


class OrientationEstimator:
    """Per-sensor Madgwick filters fed by frames; thread-safe; gives the 36-number observation.

    Until `calibrate_from_collected` is called it only collects frames. Each sensor's filter step
    is the time between its consecutive board timestamps, clamped to `max_dt` after a gap (a gap
    is counted in `gaps`).

    Args:
      n_sensors: number of IMUs.
      beta: Madgwick gain, rad/s.
      max_dt: longest filter step, seconds.
    """

    def __init__(self, n_sensors: int = N_SENSORS, beta: float = DEFAULT_BETA, max_dt: float = 0.2):
        self.n_sensors, self.beta, self.max_dt = n_sensors, beta, max_dt
        self.gaps = 0
        self._collected: list[Frame] = []
        self._filters: list[Madgwick] | None = None
        self._bias: list[np.ndarray] | None = None
        self._last_stamp: dict[int, int] = {}
        self._lock = threading.Lock()

    def on_frame(self, frame: Frame) -> None:
        """Collects (before calibration) or filters (after) one frame."""
        with self._lock:
            if self._filters is None:
                self._collected.append(frame)
                return
            last = self._last_stamp.get(frame.sensor)
            self._last_stamp[frame.sensor] = frame.stamp_us
            if last is None:
                return
            dt = ((frame.stamp_us - last) % (1 << 32)) * 1e-6
            if dt > self.max_dt:
                self.gaps += 1
                dt = self.max_dt
            gyro = np.asarray(frame.gyro) - self._bias[frame.sensor]
            self._filters[frame.sensor].update(gyro, np.asarray(frame.accel), dt)

    def calibrate_from_collected(self, **kwargs) -> list[Calibration]:
        """Calibrates on the frames collected so far and starts filtering."""
        with self._lock:
            frames, self._collected = self._collected, []
            cals = calibrate(frames, self.n_sensors, **kwargs)
            self._bias = [c.gyro_bias for c in cals]
            self._filters = [Madgwick(q0=c.q0, beta=self.beta) for c in cals]
            # filtering starts from each sensor's last calibration sample
            for f in frames:
                self._last_stamp[f.sensor] = f.stamp_us
            return cals

    @property
    def n_collected(self) -> int:
        with self._lock:
            return len(self._collected)

    def observation(self) -> np.ndarray:
        """(36,) float32: the four rotation matrices (sensor -> world), base to tip, row-major."""
        with self._lock:
            if self._filters is None:
                raise HardwareFault("IMU: observation requested before calibration")
            return np.concatenate([f.matrix.reshape(9) for f in self._filters]).astype(np.float32)
