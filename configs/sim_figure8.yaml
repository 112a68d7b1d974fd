# The bundled simulated sample: a figure-eight (eskf.simulate.FigureEightTrajectory) sampled at
# 200 Hz with ADIS16448-like noise (the EuRoC values). Generate and propagate it with:
#   eskf simulate --config configs/sim_figure8.yaml --trajectory figure8 --duration 30 --seed 0 --out sim_figure8
#   eskf propagate sim_figure8/imu0.csv --config configs/sim_figure8.yaml \
#        --init sim_figure8/groundtruth.csv --out est.txt --covariance est_cov.npz
imu:
  gyroscope_noise_density: 1.6968e-04
  gyroscope_random_walk: 1.9393e-05
  accelerometer_noise_density: 2.0e-3
  accelerometer_random_walk: 3.0e-3
  update_rate: 200.0
model:
  frame: local
  gravity: [0.0, 0.0, -9.81]
propagation:
  integrator: rk4
  discretization: van_loan
  phi: expm
  gap_threshold: 0.05
  gap_policy: error
initial_state:
  gyro_bias: [0.0, 0.0, 0.0]    # also the simulator's initial biases
  accel_bias: [0.0, 0.0, 0.0]
  sigma: {theta: 0.001, bg: 1.0e-4, v: 0.001, ba: 1.0e-3, p: 0.001}
input:
  format: auto               # EuRoC CSV detected from its header; bags and .mat by name
