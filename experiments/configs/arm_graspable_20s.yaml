# arm_graspable.yaml with the time a blind search needs, and a servo that stalls (session 9).
# - task_time 20 s (100 control steps, was 8 s): a blind grasp must touch the object before it
#   can place the arm round it. In 8 s a raster search touches it in 23 % of episodes and a
#   blind two-touch grasp (jaxiil/arm/touch_grasp.py) lifts 9 %; in 20 s 73 % and 34 %, in
#   24 s 96 % and 46 % (experiments/scripts/teacher_probe.py, 256 episodes).
# - tendons.stall_tension 130 N: an MX-28's 2.5 N m stall torque on a 19 mm spool (the spool's
#   radius is this library's assumption). Beyond ~150 N the backbone compresses 15 % and the
#   explicit rod blows up (docs/arm.md); the real servo cannot pull that hard anyway.
# Load it with `env: {name: blind_grasp, config: experiments/configs/arm_graspable_20s.yaml}`.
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
  mass: [0.02, 0.15]          # kg; the finger's pinch holds these (of 0.2-0.3 kg it lifted ~20 %)
  friction: [0.6, 0.9]        # silicone on plastic or glass
  ground_friction: 0.5
  region_x: [-0.15, 0.15]
  region_y: [-0.15, 0.15]
task:
  dt: 2.0e-4
  task_time: 20.0              # s before the lift test: time to touch, go round and touch again
  samples_per_step: 2
