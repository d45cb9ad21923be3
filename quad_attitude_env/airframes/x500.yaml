# Holybro X500 (PX4's reference 500 mm airframe, 10-inch props, 2 kg), as PX4's Gazebo model simulates it.
name: x500
description: "Holybro X500 as PX4's Gazebo (gz) x500 model, 2.0 kg, 'x' frame, 10-inch props"
mass: 2.0                 # kg
inertia: [0.02166666666666667, 0.02166666666666667, 0.04000000000000001]   # kg m^2
arm: 0.2475               # m: rotors at (±0.175, ±0.175) m
frame: "x"
thrust_coef_rad_s: 8.54858e-6             # N/(rad/s)^2
drag_coef_rad_s: 1.3677728e-7             # N m/(rad/s)^2 = momentConstant 0.016 m x motorConstant
motor_tau: 0.025          # s
rad_s_min: 0.0            # rad/s
rad_s_max: 1000.0         # rad/s
sources:
  all: "PX4-Autopilot Tools/simulation/gz/models/x500_base/model.sdf (inertial) and x500/model.sdf
    (MulticopterMotorModel plugins); rotor positions from the PX4 ROMFS airframe 'Gazebo x500' (CA_ROTORn_PX/PY)"
  mass: "x500_base model.sdf: <mass>2.0</mass>"
  inertia: "x500_base model.sdf: ixx = iyy = 0.021667, izz = 0.04 kg m^2"
  arm: "PX4 ROMFS airframe Gazebo x500: CA_ROTOR0_PX = CA_ROTOR0_PY = 0.175 m"
  thrust_coef_rad_s: "x500 model.sdf: motorConstant 8.54858e-06 N/(rad/s)^2"
  drag_coef_rad_s: "x500 model.sdf: momentConstant 0.016 m"
  motor_tau: "x500 model.sdf: timeConstantDown 0.025 s (timeConstantUp 0.0125 s; one lag here, the slower)"
  rad_s_min: "motor stopped at zero command"
  rad_s_max: "x500 model.sdf: maxRotVelocity 1000 rad/s"
