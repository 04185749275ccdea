"""The IMU frame format, parser and the real pyserial reader on an emulated board (a pty)."""

import struct
import threading
import time

import numpy as np
import pytest

from jaxiil.deploy.faults import HardwareFault
from jaxiil.deploy.imu import (
    FRAME_LEN,
    FrameParser,
    ImuReader,
    OrientationEstimator,
    calibrate,
    crc16,
    encode_frame,
)

from .imu_emulator import G, ImuEmulator, hanging_still

WAIT = 10.0  # generous: a shared CI core may be slow; every wait ends on an event long before


def _good(sensor, stamp, value=1.0):
    return encode_frame(sensor, stamp, (0.0, value, G), (0.1 * value, 0.0, -0.1))


def _corrupt(frame):
    b = bytearray(frame)
    b[10] ^= 0x40  # a flipped bit inside the accelerometer's x
    return bytes(b)


def test_crc_check_value_and_frame_layout():
    assert crc16(b"123456789") == 0x29B1  # the CRC-16/CCITT-FALSE check value
    f = encode_frame(2, 0xDEADBEEF, (1.0, 2.0, 3.0), (4.0, 5.0, 6.0))
    assert len(f) == FRAME_LEN and f[:2] == b"\xa5\x5a" and f[2] == 2
    assert struct.unpack_from("<I", f, 3)[0] == 0xDEADBEEF
    assert struct.unpack_from("<6f", f, 7) == (1.0, 2.0, 3.0, 4.0, 5.0, 6.0)
    assert struct.unpack_from("<H", f, 31)[0] == crc16(f[2:31])


def test_parser_drops_and_counts_each_fault_and_resynchronises():
    p = FrameParser()
    stream = (
        b"\x00junk\xa5"
        + _good(0, 100, 1.0)
        + _corrupt(_good(1, 100))
        + _good(1, 101, 2.0)[:20]  # truncated: the next frame follows at once
        + _good(2, 100, 3.0)
        + _good(0, 100, 9.0)  # late: same timestamp as sensor 0's last frame
        + _good(0, 50, 9.0)  # late: older
        + _good(7, 100)  # no such sensor
        + encode_frame(3, 100, (np.nan, 0, 0), (0, 0, 0))
        + _good(3, 200, 4.0)
    )
    got = []
    # byte by byte and in one go must give the same frames: frames straddle reads
    for chunk in (stream[i : i + 1] for i in range(len(stream))):
        got += list(p.feed(chunk))
    assert [(f.sensor, f.stamp_us, f.accel[1]) for f in got] == [
        (0, 100, 1.0),
        (2, 100, 3.0),
        (3, 200, 4.0),
    ]
    s = p.stats
    assert (s.accepted, s.crc, s.late, s.bad_id, s.bad_value) == (3, 2, 2, 1, 1)
    assert s.junk_bytes >= 5


def test_timestamp_wrap_is_not_late():
    p = FrameParser()
    frames = list(p.feed(_good(0, 0xFFFFFF00) + _good(0, 0x00000010)))
    assert len(frames) == 2 and p.stats.late == 0


class _Collector:
    """on_frame callback that sets an event once n frames arrived."""

    def __init__(self, n):
        self.n, self.frames, self.done = n, [], threading.Event()

    def __call__(self, frame):
        self.frames.append(frame)
        if len(self.frames) >= self.n:
            self.done.set()


def test_reader_over_pyserial_counts_bad_frames():
    good = [_good(s, 1000 + k, float(k)) for k in range(5) for s in range(4)]
    stream = b"".join(good[:8])
    stream += _corrupt(_good(0, 2000)) + _good(1, 2000)[:15]  # corrupted, truncated
    stream += _good(2, 1000, 7.0)  # late
    stream += b"".join(good[8:])
    col = _Collector(len(good))
    with ImuEmulator() as emu, ImuReader(emu.port, on_frame=col) as reader:
        emu.write(stream)
        assert col.done.wait(WAIT), f"only {len(col.frames)} frames arrived"
        assert [(f.sensor, f.stamp_us) for f in col.frames] == [
            (s, 1000 + k) for k in range(5) for s in range(4)
        ]
        assert (reader.stats.crc, reader.stats.late, reader.stats.accepted) == (2, 1, 20)
        assert reader.error is None


def _wait_for(cond, timeout=WAIT):
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if cond():
            return True
        time.sleep(0.01)
    return False


def test_stalled_stream_is_detected_and_recovers():
    col = _Collector(8)
    with ImuEmulator().start() as emu, ImuReader(emu.port, on_frame=col) as reader:
        assert col.done.wait(WAIT)
        assert _wait_for(lambda: reader.stalled(0.5) == [])
        emu.pause()
        assert _wait_for(lambda: reader.stalled(0.3) == [0, 1, 2, 3])
        emu.resume()
        assert _wait_for(lambda: reader.stalled(0.3) == [])


def test_a_sensor_that_has_not_sent_yet_gets_the_first_frame_timeout():
    """Before its first frame a sensor is stalled only after `first_frame_timeout_s` from the
    port's opening; after it, the stall timeout runs from its last frame."""
    now = [100.0]
    emu = ImuEmulator()  # not streaming yet: a board still booting
    try:
        with ImuReader(emu.port, clock=lambda: now[0]) as reader:
            assert reader.started_at == 100.0
            now[0] = 101.5  # past the stall timeout, inside the first-frame timeout
            assert reader.stalled(0.5, first_frame_timeout_s=2.0) == []
            assert reader.stalled(0.5) == [0, 1, 2, 3]  # without a first-frame timeout
            now[0] = 102.1
            assert reader.stalled(0.5, first_frame_timeout_s=2.0) == [0, 1, 2, 3]
            assert not any(reader.has_sent(s) for s in range(4))
            emu.start()
            assert _wait_for(lambda: all(reader.has_sent(s) for s in range(4)))
            # frames arrived at host time 102.1: the stall timeout now counts from there
            assert reader.stalled(0.5, first_frame_timeout_s=2.0) == []
            now[0] = 102.7
            assert reader.stalled(0.5, first_frame_timeout_s=5.0) == [0, 1, 2, 3]
    finally:
        emu.close()


def test_closed_port_is_reported():
    emu = ImuEmulator()
    reader = ImuReader(emu.port).start()
    try:
        emu.close()
        assert _wait_for(lambda: reader.error is not None)
        assert "read failed" in reader.error
    finally:
        reader.stop()


def test_missing_port_is_a_hardware_fault(tmp_path):
    with pytest.raises(HardwareFault, match="cannot open"):
        ImuReader(str(tmp_path / "no-such-tty")).start()


def test_calibration_then_orientations_through_the_pty():
    est = OrientationEstimator(beta=0.1)
    with ImuEmulator().start() as emu, ImuReader(emu.port, on_frame=est.on_frame):
        assert _wait_for(lambda: est.n_collected >= 4 * 15)
        cals = est.calibrate_from_collected(min_samples=10)
        accel, gyro = hanging_still(0.0)
        for s, cal in enumerate(cals):
            np.testing.assert_allclose(cal.gyro_bias, gyro[s], atol=1e-6)
        time.sleep(0.3)  # let the filters run on live frames
        obs = est.observation()
    mats = obs.reshape(4, 3, 3)
    for s in range(4):
        # each sensor's "up" must be the measured gravity direction, and R a rotation
        np.testing.assert_allclose(mats[s].T @ [0, 0, 1], accel[s] / G, atol=1e-3)
        np.testing.assert_allclose(mats[s] @ mats[s].T, np.eye(3), atol=1e-5)


def test_calibration_refuses_motion_missing_sensors_and_wrong_units():
    from jaxiil.deploy.imu import Frame

    rng = np.random.default_rng(0)
    still = [Frame(s, k, (0, 0, G), (0, 0, 0)) for k in range(20) for s in range(4)]
    assert len(calibrate(still)) == 4
    with pytest.raises(HardwareFault, match="sensor 3 sent 0 frames"):
        calibrate([f for f in still if f.sensor != 3])
    moving = [Frame(f.sensor, f.stamp_us, f.accel, tuple(rng.normal(0, 0.5, 3))) for f in still]
    with pytest.raises(HardwareFault, match="sensor 0 moved"):
        calibrate(moving)
    in_g = [Frame(f.sensor, f.stamp_us, (0, 0, 1.0), f.gyro) for f in still]
    with pytest.raises(HardwareFault, match="units or scale"):
        calibrate(in_g)


def test_estimator_removes_bias_uses_board_time_and_clamps_gaps():
    from jaxiil.deploy.imu import Frame

    bias = np.array([0.02, -0.01, 0.03])
    est = OrientationEstimator(beta=0.05, max_dt=0.2)
    for k in range(20):  # at rest, level
        for s in range(4):
            est.on_frame(Frame(s, 26_000 * k, (0, 0, G), tuple(bias)))
    est.calibrate_from_collected(min_samples=10)
    rate, stamp = 0.5, 26_000 * 19  # yaw at 0.5 rad/s for 2 s of board time, 26 ms steps
    for _ in range(77):
        stamp += 26_000
        for s in range(4):
            est.on_frame(Frame(s, stamp, (0, 0, G), tuple(bias + [0, 0, rate])))

    def yaws():
        mats = est.observation().reshape(4, 3, 3)
        return np.arctan2(mats[:, 1, 0], mats[:, 0, 0])

    yaw = yaws()
    np.testing.assert_allclose(yaw, rate * 77 * 0.026, atol=1e-6)
    assert est.gaps == 0
    for s in range(4):  # a 5 s hole in the stream: integrated as max_dt, and counted
        est.on_frame(Frame(s, stamp + 5_000_000, (0, 0, G), tuple(bias + [0, 0, rate])))
    yaw2 = yaws()
    np.testing.assert_allclose(yaw2 - yaw, rate * 0.2, atol=1e-6)
    assert est.gaps == 4
