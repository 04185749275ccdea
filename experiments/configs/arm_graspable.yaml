# A task design in which a privileged scripted grasp (jaxiil/arm/scripted.py) lifts the object:
# the blind-grasp task of arm_default.yaml with a finger tendon routing, a stiffer arm, a longer
# spool travel, a tall light cylinder and a base workspace that reaches round the object region.
# Load it with `env: {name: blind_grasp, config: experiments/configs/arm_graspable.yaml}`.
# Keys not given here take the defaults (see arm_default.yaml for every key).
arm:
  n_elem: 10
  youngs_modulus: 2.0e6       # Pa: stiff enough that the horizontal finger droops little
tendons:
  routing: finger             # tendon 1: elbow over [start, split); tendon 2: curls the finger below split
  start: 0.1
  split: 0.3
  max_pull: 0.12              # the curl's tension shortens the backbone: the spools reel in more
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
  task_time: 8.0
  samples_per_step: 2
