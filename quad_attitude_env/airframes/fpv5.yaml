# A 5-inch racing / agile quadrotor (0.75 kg with battery, 'x' frame): the UZH RPG agile platform.
name: fpv5
description: "5-inch agile racing quad (UZH RPG Agilicious/NeuroBEM class), 0.75 kg, 'x' frame"
mass: 0.752               # kg
inertia: [2.5e-3, 2.1e-3, 4.3e-3]         # kg m^2
arm: 0.125                # m (rotor at (0.075, 0.10) m from the centre: 0.125 m; modelled at 45 degrees)
frame: "x"
thrust_coef_rad_s: 1.562522e-6            # N/(rad/s)^2
drag_coef_rad_s: 3.4375e-8                # N m/(rad/s)^2 = kappa 0.022 m x thrust_coef_rad_s
motor_tau: 0.033          # s
rad_s_min: 150.0          # rad/s
rad_s_max: 2332.0         # rad/s: where c_T n^2 reaches the 8.5 N thrust limit of one motor
sources:
  all: "Foehn et al., 'Agilicious: Open-source and open-hardware agile quadrotor for vision-based flight',
    Science Robotics 2022, and Bauersfeld et al., 'NeuroBEM: Hybrid Aerodynamic Quadrotor Model', RSS 2021
    (same 5-inch platform); the values of the agilicious quadrotor parameter file (kingfisher.yaml: mass, inertia,
    thrust_map, kappa, motor_tau, motor_omega_min/max, thrust_max) as recalled, then cross-checked against public
    code that copies that parameter set (the file itself was not reachable): thrust_map 1.562522e-6, kappa 0.022,
    motor_tau 0.033 s, motor_omega 150-2800 rad/s, thrust_max 8.5 N and rotor positions (0.075, 0.10) m agree;
    the mass is 0.752 kg in some copies and 0.772-0.774 kg in others; the inertia is (2.5, 2.1, 4.3)e-3 in some
    and (2.41, 1.80, 3.76)e-3 kg m^2 in others. Mass and inertia are therefore uncertain to ~3 % and ~15 %"
  mass: "agilicious kingfisher: 0.752 kg"
  inertia: "agilicious kingfisher / NeuroBEM: diag(2.5e-3, 2.1e-3, 4.3e-3) kg m^2"
  arm: "agilicious kingfisher: rotor positions (±0.075, ±0.10) m"
  thrust_coef_rad_s: "agilicious kingfisher thrust_map c2 = 1.562522e-6 N/(rad/s)^2"
  drag_coef_rad_s: "agilicious kingfisher kappa = 0.022 m (torque/thrust)"
  motor_tau: "agilicious kingfisher motor_tau = 0.033 s"
  rad_s_min: "agilicious kingfisher motor_omega_min = 150 rad/s"
  rad_s_max: "agilicious kingfisher thrust_max = 8.5 N per motor (motor_omega_max 2800 rad/s is above it)"
