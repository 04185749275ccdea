# The soft arm and the blind-grasp task (jaxiil/arm). Lengths in metres, masses in kilograms,
# times in seconds. A key marked "range ok" may be a range [lo, hi], drawn uniformly per env at
# each reset (domain randomisation). Unknown keys are an error.
arm:
  n_elem: 20                  # Cosserat rod elements
  length: 0.30                # rest length of the arm
  radius: 0.012               # cross-section radius (contact surface and stiffness)
  density: 1100.0             # kg/m^3 (silicone)
  youngs_modulus: 1.0e6       # Pa, E (range ok)
  poisson_ratio: 0.5          # G = E / (2 (1 + nu)); 0.5: incompressible, G = E / 3
  damping: 2.0                # 1/s, linear damping rate of the rod's velocities (range ok)
  base_height: 0.32           # height of the clamp above the ground; the tip hangs 2 cm above it
tendons:
  routing: helix              # helix: two crossed helices of opposite handedness | straight: antagonistic pair
                              # | finger: tendon 1 bends an elbow over [start, split), tendon 2 curls the
                              #   part below split a quarter turn round from it (see jaxiil/arm/tendons.py)
  offset: 0.008               # distance of each tendon from the centreline (< radius)
  turns: 0.5                  # helix turns over the arm's length (helix only); they cross at L / (4 turns)
  phase_deg: 0.0              # angle of tendon 1 at the base, from d1 towards d2
  start: 0.0                  # fraction of the length where the routing begins; above it the tendons run
                              #   on the centreline (tension, no bending), so only the part below bends
  split: 0.3                  # finger only: fraction where tendon 1's elbow ends and tendon 2's curl begins
  stiffness: 1.0e4            # N/m, tendon elasticity: T = k * max(stretch, 0) (range ok)
  slack: 0.001                # tendon length beyond the straight arm's path when the spool is at 0
  max_pull: 0.05              # spool travel at command +1 (command -1: released)
  speed: 0.05                 # m/s, servo speed limit of the spool
  friction: 0.0               # capstan coefficient mu of the tendon in its channel (0: frictionless)
  friction_length: 5.0e-4     # m of the tendon's sliding over which its friction reverses (hysteresis width)
  stall_tension: 0.0          # N the servo's torque holds at most (torque / spool radius); 0: no limit
base:
  workspace_x: [-0.15, 0.15]  # bounds of the base target in x
  workspace_y: [-0.15, 0.15]  # bounds of the base target in y
  start: [0.0, 0.0]           # base x, y at reset
  speed: 0.1                  # m/s of the target at command 1 (base commands are velocities)
  settling_time: 0.4          # PID design: 2 % settling time of the dominant poles
  overshoot: 0.05             # PID design: step overshoot of the dominant poles
  integral_pole_ratio: 5.0    # PID design: the third pole this many times faster
sensors:
  imu_fractions: [0.2, 0.45, 0.7, 0.95]   # IMU positions along the arm, base to tip (fractions of length)
  raw: false                  # also put the IMU chips' readings in info at every sample (imu_raw)
  phase_oracle: false         # diagnostic, never for a robot: the privileged phase appended to the observation
object:
  shape: cylinder             # cylinder (training) | box | bottle | spheres | capsule (generalisation)
  radius: 0.035               # size across: cylinder radius, half the box side, ... (range ok)
  height: 0.14                # size along: cylinder height, capsule length, ... (range ok)
  mass: 0.1                   # kg (range ok)
  friction: 0.6               # arm-object Coulomb coefficient (range ok)
  ground_friction: 0.5        # object-ground Coulomb coefficient (range ok)
  region_x: [-0.15, 0.15]     # placement bounds of the object's centre in x
  region_y: [-0.15, 0.15]     # placement bounds of the object's centre in y
  clearance: 0.01             # at least this gap between the object and the hanging arm at reset
task:
  control_hz: 5.0             # policy rate (1 / (control_hz * dt) substeps a control step)
  dt: 1.0e-4                  # rod substep
  samples_per_step: 4         # privileged measures (contact, coverage, wrap) taken this often a step
  task_time: 40.0             # seconds of exploration and grasping before the lift test
  lift_height: 0.05           # the base rises this much in the lift test; success: object rose >= half
  lift_time: 2.0              # seconds of the rise
  hold_time: 1.0              # seconds held at the top; the object must stay up throughout
  contact_threshold: 0.01     # N on an element counting as contact with the object
  encounter_force: 0.0        # N, a step's mean force on an element that starts the encounter; 0: the first contact
  settle_time: 2.0            # seconds simulated once to settle the cached rest state
coverage:
  cells: 12                   # cells per side of the exploration grid
  margin: 0.05                # the grid spans the workspace grown by this on every side
rewards:
  new_cell: 1.0               # exploration: per newly visited cell
  tip_oscillation: 1.0        # exploration: per m/s of tip velocity fluctuation (std over the step)
  exploration_knock_over: 0.0 # exploration: penalty when the object tips past 45 degrees (beyond the paper)
  exploration_encounter: 0.0  # exploration: bonus once, at the step the encounter begins (beyond the paper)
  contact: 1.0                # grasp: times the share of elements in contact now and a step ago
  enclosure: 5.0              # grasp: per turn of new best wrap around the object
  force: 0.1                  # grasp: per newton of contact force above force_limit (each element)
  force_limit: 5.0            # N per element tolerated without penalty
  knock_over: 5.0             # grasp: penalty when the object tips past 45 degrees
  contact_loss: 1.0           # grasp: penalty when all contact is lost
  success: 20.0               # grasp: bonus at the end of a successful lift
  exploration_scale: 1.0      # reward = exploration_scale * r_exploration + grasp_scale * r_grasp
  grasp_scale: 1.0            # (the learners read either part from info)
