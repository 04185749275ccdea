# The reference soft arm (issue 2) hanging under gravity, bent by a tip torque, brushing a cylinder.
rod:      {n_elem: 20, length: 0.30, radius: 0.012, density: 1100.0,   # metres, kg/m^3
           youngs_modulus: 1.0e6, shear_modulus: 3.333e5,                 # Pa
           base: [0, 0, 0], direction: [0, 0, -1], normal: [1, 0, 0]}     # hangs down from the origin
sim:      {dt: 1.0e-4, duration: 2.0, save_every: 500, gravity: [0, 0, -9.81], damping: 2.0}
boundary: clamped          # node 0 held at the base, element 0 through its half element
loads:
  - {kind: tip_torque, value: [0.0, -0.05, 0.0]}   # N m, world frame: curls the arm towards +x
obstacles:
  - {kind: cylinder, center: [0.07, 0, -0.24], axis: [0, 1, 0], radius: 0.025, length: 0.2, friction: 0.4}
  - {kind: plane, point: [0, 0, -0.35], normal: [0, 0, 1], friction: 0.5}
