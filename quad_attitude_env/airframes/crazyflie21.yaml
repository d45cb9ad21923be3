# Bitcraze Crazyflie 2.x (27-35 g nano quadrotor, 'x' frame, 46 mm coreless motors, 45 mm props).
name: crazyflie21
description: "Bitcraze Crazyflie 2.1, 30 g, 'x' frame"
mass: 0.030               # kg (with battery; Förster 2015 weighs a Crazyflie 2.0 at 27 g)
inertia: [1.43e-5, 1.43e-5, 2.89e-5]      # kg m^2
arm: 0.043                # m
frame: "x"
thrust_coef_rad_s: 2.3e-8 # N/(rad/s)^2
drag_coef_rad_s: 7.8e-10  # N m/(rad/s)^2
motor_tau: 0.072          # s
rad_s_min: 0.0            # rad/s
rad_s_max: 2500.0         # rad/s
sources:
  all: "RotorPy, rotorpy/vehicles/crazyflie_params.py (spencerfolk/rotorpy), which cites J. Förster, 'System
    Identification of the Crazyflie 2.0 Nano Quadrocopter', ETH Zurich, 2015, and Bitcraze's thrust and rpm
    measurements (bitcraze.io/2015/02/measuring-propeller-rpm-part-3, wiki.bitcraze.io/misc:investigations:thrust)"
  mass: "RotorPy crazyflie_params.py: 0.03 kg"
  inertia: "RotorPy crazyflie_params.py: Ixx = Iyy = 1.43e-5, Izz = 2.89e-5 kg m^2"
  arm: "RotorPy crazyflie_params.py: d = 0.043 m, rotors at 45 degrees ('x')"
  thrust_coef_rad_s: "RotorPy crazyflie_params.py k_eta = 2.3e-8 N/(rad/s)^2 (Förster 2015; 14.5 g at 2500 rad/s)"
  drag_coef_rad_s: "RotorPy crazyflie_params.py k_m = 7.8e-10 N m/(rad/s)^2 (Förster 2015)"
  motor_tau: "RotorPy crazyflie_params.py tau_m = 0.072 s"
  rad_s_min: "RotorPy crazyflie_params.py rotor_speed_min = 0 rad/s"
  rad_s_max: "RotorPy crazyflie_params.py rotor_speed_max = 2500 rad/s"
