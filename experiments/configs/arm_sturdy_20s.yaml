# arm_graspable_20s.yaml with objects a push at the raised finger's height does not topple, and
# the encounter started at a push the IMUs show (session 16). A learned search meets the
# objects with the raised finger at ~0.24-0.28 m, where a horizontal push F topples a standing
# cylinder once F h > m g r; arm_stable_20s.yaml's 0.12-0.15 kg objects go at 0.08-0.18 N there.
# These are the heaviest the privileged grasp still lifts, at the width it grips
# (experiments/scripts/lift_capacity.py: after a raster search it lifts a 0.25 kg cylinder of
# r = 3 cm in 94 % of the early contacts, 0.3 kg in 28 %, and almost none at r = 3.5 cm, nor at
# 2 cm with the plan's default curl, 0.65; curl 0.7 lifts 2 cm objects too, session 17's
# grasp_plan_sweep.py): 0.22-0.28 kg, r 2.8-3.2 cm, which take 0.23-0.34 N at 0.26 m. So the
# encounter (`task.encounter_force`, a step's mean force on an element) starts at 0.2 N, below
# that. After cpu_touch_iil.yaml's search, a network reading the IMU history tells that push
# within 2 control steps in 79 % of the episodes that have one, against 39 % for a clock
# (experiments/scripts/distill_probe.py --phase-threshold 0.2), 22 % of the objects fall
# before it (63 % before the 0.3 N push on arm_firm_20s.yaml) and the privileged grasp, from
# it, lifts 27 % (5 %) (experiments/scripts/search_probe.py; docs/results.md, session 16).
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
  encounter_force: 0.2        # N, a step's mean force on an element: a push the IMUs show
