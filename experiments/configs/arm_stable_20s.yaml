# arm_graspable_20s.yaml with objects that a firm touch does not move (session 14): the heaviest
# masses of its range (0.12-0.15 kg, which the finger still lifts) on a rubber foot (ground
# friction 1.0). A horizontal push F at height h topples a cylinder of radius r when
# F h > m g r: at h = 0.1 m, 0.24-0.44 N here (r 2-3 cm) against 0.04-0.44 N for the 20-150 g
# objects of arm_graspable_20s.yaml; sliding takes 1.2-1.5 N (0.1-0.74 N there). On these, a
# push over 0.3 N is read from the IMUs (experiments/scripts/distill_probe.py;
# docs/results.md, session 14). But only low down: a learned search meets them with the raised
# finger at ~0.24-0.28 m, where they topple at 0.08-0.18 N, and most fall before a 0.3 N push
# (experiments/scripts/search_probe.py; docs/results.md, session 15).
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
