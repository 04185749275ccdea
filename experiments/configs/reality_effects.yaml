# An effect set a real soft arm would plausibly show (docs/reality.md), in the YAML form of
# `jaxiil gap simulate --effects-file`. Run: jaxiil gap simulate --effects-file
# experiments/configs/reality_effects.yaml --trials 8 --out runs/logs
seed: 0                                  # what the effects draw: mounting axes, directions, noise
effects:
  imu_misalignment: 3.0                  # deg, each IMU glued rotated about a random axis
  imu_filter: {magnitude: 0.3, beta: 0.05, noise: 1.0}  # deg/s residual gyro bias; Madgwick gain; noise scale
  sensor_latency: 40.0                   # ms, the orientation stream's delay
  tendon_friction: 0.1                   # capstan mu of the tendon channels
  tendon_slack: 1.0                      # mm extra tendon length and servo backlash band
  actuator_latency: 30.0                 # ms, the tendon commands' delay
  base_lag: 0.1                          # s added to the base PID's settling time
  stiffness: 0.15                        # E_real / E_nominal - 1
  damping: 0.3                           # nu_real / nu_nominal - 1
  precurvature: {magnitude: 0.3, direction_deg: 0.0}    # 1/m rest curvature and its direction
  imu_mass: 3.0                          # g per IMU
