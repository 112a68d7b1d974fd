# x-io Fusion example log (sensor_data.csv): rates in deg/s, accelerations in g, time in s,
# about 99 Hz with jitter and ~30 ms gaps. Noise densities are ASSUMED (not given by the log).
# Use with:  eskf propagate sensor_data.csv --config configs/xio.yaml --init-static 5 --out xio.txt
imu:
  gyroscope_noise_density: 3.0e-4         # [rad/s/sqrt(Hz)]   assumed
  gyroscope_random_walk: 3.0e-5           # [rad/s^2/sqrt(Hz)] assumed
  accelerometer_noise_density: 2.0e-3     # [m/s^2/sqrt(Hz)]   assumed
  accelerometer_random_walk: 5.0e-4       # [m/s^3/sqrt(Hz)]   assumed
  update_rate: 100.0
model:
  frame: local
  gravity: [0.0, 0.0, -9.81]
propagation:
  integrator: rk4
  discretization: van_loan
  gap_threshold: 0.1           # [s]: the log has ~30 ms gaps, which are not errors
  gap_policy: warn
initial_state:
  sigma: {theta: 0.02, bg: 0.005, v: 0.01, ba: 0.1, p: 0.01}
input:
  format: csv
  columns: ["Time (s)", "Gyroscope X (deg/s)", "Gyroscope Y (deg/s)", "Gyroscope Z (deg/s)",
            "Accelerometer X (g)", "Accelerometer Y (g)", "Accelerometer Z (g)"]
  time_unit: s
  gyro_unit: deg/s
  accel_unit: g
  delimiter: ","
