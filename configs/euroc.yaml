# EuRoC MAV datasets (VI-Sensor, ADIS16448 IMU, 200 Hz).
# Noise densities copied unmodified from the dataset's imu0/sensor.yaml (Kalibr units).
# Use with:  eskf propagate MH_01/imu0.csv --config configs/euroc.yaml --init MH_01/groundtruth_pose.txt ...
imu:
  gyroscope_noise_density: 1.6968e-04     # [rad/s/sqrt(Hz)]
  gyroscope_random_walk: 1.9393e-05       # [rad/s^2/sqrt(Hz)]
  accelerometer_noise_density: 2.0000e-3  # [m/s^2/sqrt(Hz)]
  accelerometer_random_walk: 3.0000e-3    # [m/s^3/sqrt(Hz)]
  update_rate: 200.0                      # [Hz]
model:
  frame: local               # gravity-aligned world frame, z up (EuRoC ground truth)
  gravity: [0.0, 0.0, -9.81] # [m/s^2]
propagation:
  integrator: rk4
  discretization: van_loan
  phi: expm
  noise_inflation: 1.0
  gap_threshold: 0.05        # [s] = 10 samples
  gap_policy: error
  duplicates: error
initial_state:
  # Biases of the EuRoC ADIS16448 are large (|bg_z| ~ 0.08 rad/s) and similar across sequences:
  # these are the V1_02 ground-truth values (the MH_01 static segment 22-30 s gives
  # bg = [-0.0032, 0.0208, 0.0798]). A EuRoC state ground truth (--init) replaces them.
  gyro_bias: [-0.002153, 0.020744, 0.075806]   # [rad/s]
  accel_bias: [-0.013337, 0.103464, 0.093086]  # [m/s^2]
  sigma:                       # initial 1-sigma per error block
    theta: 0.01                # [rad]
    bg: 0.005                  # [rad/s]
    v: 0.05                    # [m/s]
    ba: 0.1                    # [m/s^2]
    p: 0.01                    # [m]
  static_max_gyro_std: 0.05    # [rad/s]
  static_max_accel_std: 0.3    # [m/s^2]
input:
  format: auto               # EuRoC CSV detected from its header; bags and .mat by name
