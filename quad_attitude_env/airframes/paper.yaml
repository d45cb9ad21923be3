# The seed paper's vehicle: Table 1 exactly, plus the project's documented choices for what Table 1 leaves out
# (quad_attitude_env.params.QuadParams). The default airframe: every seed result and fingerprint is this one.
# Not physical in yaw (the consistency check says why): Jz is below Jx and c_M/c_T = 0.112 m.
name: paper
description: "Seed paper, Table 1 (1.2 kg, 0.275 m arm, '+' frame, 10-inch class)"
mass: 1.2                 # kg
gravity: 9.81             # m/s^2
inertia: [6.230e-3, 6.230e-3, 1.120e-3]   # kg m^2, principal (Jx, Jy, Jz)
arm: 0.275                # m, centre of mass to rotor axis
frame: "+"
thrust_coef: 1.335e-7     # N/rpm^2
drag_coef: 1.5e-8         # N m/rpm^2
motor_tau: 0.03           # s
rpm_min: 1000.0           # rpm
rpm_max: 8000.0           # rpm
sources:
  mass: "seed paper, Table 1"
  gravity: "seed paper, Table 1"
  inertia: "seed paper, Table 1"
  arm: "seed paper, Table 1"
  thrust_coef: "seed paper, Table 1 (1.335e-7 N·min/r, read as N/rpm^2)"
  drag_coef: "seed paper, Table 1 (1.500e-8 N·min/r, read as N·m/rpm^2)"
  frame: "project choice: the paper's moment equations use the arm itself as moment arm ('+' layout)"
  motor_tau: "project choice: 20-50 ms measured for 10-inch motor/propeller sets; QuadParams docstring"
  rpm_min: "project choice: ESC idle"
  rpm_max: "project choice: thrust-to-weight 2.9 with Table 1's c_T"
