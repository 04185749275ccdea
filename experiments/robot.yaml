# The robot for `python -m jaxiil.deploy --policy policy.npz --config experiments/robot.yaml`.
# Units: metres, seconds, m/s², rad/s; servo positions in ticks (4096 a turn on MX-28).
# docs/deploy.md explains the wiring, the IMU frame format and how to make a dry run.

trial:                       # one trial: its phases and where its record goes
  duration_s: 140.0          # policy phase length (paper: 140 s), then the scripted lift
  control_hz: 1.0            # policy rate on the robot (paper: 1 Hz); the header's training rate is logged beside it
  calibration_s: 3.0         # the arm hangs still this long at start: gyro bias and initial orientation
  out_dir: trials            # default folder for trial logs (.npz) and journals (.jsonl)
  lift:                      # the scripted lift that tests the grasp after the policy phase
    height_m: 0.15           # base z rises by this after the trial (must fit under base.workspace.z)
    duration_s: 5.0          # seconds to rise (and, after the hold, to come back down)
    hold_s: 3.0              # seconds held at the top: the grasp counts if the object stays wrapped

imu:                         # the four IMUs' serial stream and their orientation filters
  port: /dev/ttyACM0         # the IMU board's USB serial device
  baudrate: 115200           # the board's baud rate (4 x 38 frames/s x 33 bytes needs ~50 kbit/s)
  n_sensors: 4               # IMUs, ids 0 (base) .. 3 (tip); the observation needs exactly 4
  beta: 0.05                 # Madgwick gain, rad/s: higher trusts gravity more, gyro less
  stall_timeout_s: 0.5       # no frame from a sensor for this long trips the watchdog (~19 frames at 38 Hz)
  first_frame_timeout_s: 2.0 # the first frame may take this long after the port opens (boards that reset on open)
  calibration_min_samples: 50    # frames each sensor must send during calibration
  calibration_max_gyro_std: 0.05 # rad/s; more spread means the arm moved: calibration refused
  calibration_gravity_tol: 1.0   # m/s²; the mean |accel| must be 9.81 within this (catches g vs m/s²)

motors:                      # the two tendon servos (DYNAMIXEL, protocol 2.0, position mode)
  port: /dev/ttyUSB0         # the U2D2 (or other RS-485/TTL adapter) serial device
  baudrate: 1000000          # bus baud rate set in the servos
  send_hz: 5.0               # interpolated targets sent at this rate (paper: 5 Hz), each followed by a read-back
  effort_limit: 800          # |present load| limit, MX-28 unit 0.1 % of max torque (current models: mA units, also written as Current Limit)
  effort_reads: 3            # consecutive read-backs over the limit that trip the watchdog
  packet_timeout_ms: 34.0    # wait for a status packet (the SDK's default: 2 x 16 ms latency timer + 2 ms)
  max_missed: 3              # consecutive unanswered reads after which a servo is declared gone
  servos:                    # tendon 1 first, then tendon 2 (the order of the actions)
    - id: 1                  # DYNAMIXEL id on the bus
      center: 2048           # position (ticks) at tendon command 0: the tendon just taut
      ticks_per_unit: 600    # ticks added at command +1 (the fixed scaling; the sign sets the winding direction)
      min_position: 1300     # lowest position allowed (ticks), also written to the servo's EEPROM
      max_position: 2800     # highest position allowed (ticks), also written to the servo's EEPROM
    - id: 2                  # the crossed tendon's servo
      center: 2048           # position at command 0
      ticks_per_unit: -600   # mounted mirrored: negative so that +1 pulls its tendon
      min_position: 1300     # lowest position allowed
      max_position: 2800     # highest position allowed

base:                        # the manipulator that moves the arm's base
  adapter: dry-run           # dry-run (log only, moves nothing) or udp (JSON datagrams to the manipulator bridge)
  host: 127.0.0.1            # udp: the bridge's address
  port: 9870                 # udp: the bridge's port
  mode: velocity             # velocity: actions 3-4 scale max_speed_m_s; position: they scale the workspace
  max_speed_m_s: 0.05        # horizontal speed at action ±1 (velocity mode)
  workspace:                 # box the base may move in, trial frame (origin at the start pose), metres
    x: [-0.25, 0.25]         # low, high
    y: [-0.25, 0.25]         # low, high
    z: [0.0, 0.3]            # low, high (room for the lift)
