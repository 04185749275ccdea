# arm_sturdy_20s.yaml with the encounter at the first contact, as in arm_stable_20s.yaml
# (`task.encounter_force` 0), a control of session 17: the same objects and the same arm, only
# the moment the phase switches (Eq. 1's mask and the grasp guide) changes, from a 0.2 N push
# the IMUs show to the first graze, which they do not (docs/results.md, session 14).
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
  radius: [0.028, 0.032]      # the width the finger grips (drawn per episode)
  height: [0.28, 0.32]        # above the finger (it rises to z ~ 0.26 at the elbow's right angle)
  mass: [0.22, 0.28]          # kg: the heaviest the finger lifts (toppled at 0.26 m by 0.23-0.34 N)
  friction: [0.6, 0.9]        # silicone on plastic or glass
  ground_friction: 1.0         # a rubber foot: sliding takes 2.2-2.7 N
  region_x: [-0.15, 0.15]
  region_y: [-0.15, 0.15]
task:
  dt: 2.0e-4
  task_time: 20.0              # s before the lift test: time to touch, go round and touch again
  samples_per_step: 2
  encounter_force: 0.0        # the first contact (a graze) starts the encounter
