# BROAD (Berlin Robust Orientation Estimation Assessment Dataset; Laidig et al., Data 2021, CC BY 4.0).
# IMU: myon aktos-t at 285.714 Hz. The dataset gives no noise densities: the values below are
# ASSUMED typical consumer-MEMS figures (inflate if the filter is overconfident).
# Samples have no time stamps: t = i / sampling_rate. The optical reference is body-to-ENU.
# Use with:  eskf propagate 05_undisturbed_slow_rotation_with_breaks_B.mat --config configs/broad.yaml --init-static 10 ...
imu:
  gyroscope_noise_density: 2.0e-4         # [rad/s/sqrt(Hz)]   assumed
  gyroscope_random_walk: 2.0e-5           # [rad/s^2/sqrt(Hz)] assumed
  accelerometer_noise_density: 2.0e-3     # [m/s^2/sqrt(Hz)]   assumed
  accelerometer_random_walk: 4.0e-4       # [m/s^3/sqrt(Hz)]   assumed
  update_rate: 285.714
model:
  frame: local
  gravity: [0.0, 0.0, -9.81]              # ENU world, z up
propagation:
  integrator: rk4
  discretization: van_loan
  phi: expm
  noise_inflation: 1.0
  gap_threshold: 0.05
  gap_policy: error
initial_state:
  sigma: {theta: 0.02, bg: 0.005, v: 0.01, ba: 0.1, p: 0.01}
  static_max_gyro_std: 0.05
  static_max_accel_std: 0.3
input:
  format: broad
