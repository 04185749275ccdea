# arm_stable_20s.yaml with the encounter started at a push the IMUs show (session 14):
# `task.encounter_force` 0.3 N, a step's mean force on an element (docs/arm.md, "When the
# encounter starts"). The env's phase (Eq. 1's mask, the grasp guide's start, `encounter`) then
# begins there instead of at the first 0.01 N substep peak, which a graze reaches as a push
# does. On these objects a network reading the observation history tells such a push within 5
# control steps in 65 % of the episodes that have one, where no clock can; the first contact
# it reads no better than a clock (experiments/scripts/distill_probe.py --phase-threshold 0.3;
# docs/results.md, session 14). A caution (session 15): the searches meet these objects with the
# raised finger at ~0.24-0.28 m, where they topple at 0.08-0.18 N, so most fall before the push
# that starts the encounter here (experiments/scripts/search_probe.py).
# Keys not given here take the defaults (see arm_default.yaml for every key).
arm:
  n_elem: 10
  youngs_modulus: 2.0e6       # Pa: stiff enough that the horizontal finger droops little
tendons:
  routing: finger             # tendon 1: elbow over [start, split); tendon 2: curls the finger below split
  start: 0.1
  split: 0.3
  max_pull: 0.12              # the curl's tension shortens the backbone: the spools reel in more
  stall_tension: 130.0        # N: the servo holds at most this (MX-28 on a 19 mm spool)
base:
  workspace_x: [-0.2, 0.2]    # the base stands beside the object, up to ~5 cm beyond the region
  workspace_y: [-0.2, 0.2]
object:
  shape: cylinder
  radius: [0.02, 0.03]        # a tall, light bottle or tube (drawn per episode)
  height: [0.28, 0.32]        # above the finger (it rises to z ~ 0.26 at the elbow's right angle)
  mass: [0.12, 0.15]          # kg: the heaviest the finger lifts (toppled at 0.1 m by 0.24-0.44 N)
  friction: [0.6, 0.9]        # silicone on plastic or glass
  ground_friction: 1.0         # a rubber foot: sliding takes 1.2-1.5 N
  region_x: [-0.15, 0.15]
  region_y: [-0.15, 0.15]
task:
  dt: 2.0e-4
  task_time: 20.0              # s before the lift test: time to touch, go round and touch again
  samples_per_step: 2
  encounter_force: 0.3        # N, a step's mean force on an element: the push the IMUs show
