# A `--config` for the `euroc` runner (msckf/examples/euroc.rs), read by
# `msckf::VioConfig::from_yaml_str`. Every key is optional; a key left out keeps its default
# (the values below are the defaults, for EuRoC's VI-Sensor). A misspelt key is refused with
# its path, e.g. `filter.triangulation.max_dept: unknown field`.
#
#   cargo run --release -p msckf --example euroc -- ../shared/data/euroc-v1-01/mav0 \
#       --out traj.tum --config msckf/examples/config/euroc.yaml

# The front end (`FrontEndConfig::from_yaml_str`).
frontend:
  fast_threshold: 10        # FAST intensity threshold, 0..=255
  window: 15                # KLT window, px (odd, ≤ 63)
  temporal_max_level: 2     # coarsest KLT pyramid level of the temporal track (≤ 8)
  stereo_max_level: 3       # ... of new features' stereo match, from infinite depth
  refine_max_level: 0       # ... of tracked features' stereo match, from their last match
                            # (max_level: N sets temporal and stereo both)
  forward_backward: 0.25    # forward–backward check, px (null or false: off)
  backward_start: origin    # backward track from the start point (or symmetric: Kalal's)
  backward_max_level: 0     # backward track's coarsest level
  max_new_per_frame: 60     # new corners stereo-matched per frame
  max_features: 230         # no new features while this many are tracked
  grid_rows: 6
  grid_cols: 8
  grid_per_cell: 4
  grid_min_distance: 10     # px
  ransac_threshold_px: 1.0  # temporal two-point RANSAC, px
  max_epipolar_px: 1.0      # stereo epipolar check, px
  min_depth: 0.2            # stereo depth check, m
  max_depth: 100.0

# The MSCKF (`MsckfConfig::from_yaml_str`); the camera–IMU extrinsics come from the
# `sensor.yaml` files, so `T_body_cam0`/`T_cam1_cam0` are not given here.
# The runner multiplies the four IMU densities by `--imu-noise-scale` (default 10: the
# datasheet leaves out a real flight's vibration, scale and misalignment errors; 1 for
# simulated data with exactly these densities).
filter:
  gravity: 9.81                 # m/s²
  gyro_noise_density: 1.6968e-4 # rad/s/√Hz (ADIS16448, imu0/sensor.yaml)
  gyro_random_walk: 1.9393e-5   # rad/s²/√Hz
  accel_noise_density: 2.0e-3   # m/s²/√Hz
  accel_random_walk: 3.0e-3     # m/s³/√Hz
  observation_sigma: 0.002183406113537118 # normalised image units (1 px at f = 458 px)
  observability_constraint: true
  relinearize_distance: 0.05    # m: first estimates this stale may move (OC-EKF) ...
  relinearize_max_gain: 0.1     # ... if that adds at most 10 % of yaw information
  max_clones: 20
  chi2_probability: 0.95
  max_imu_gap: 1.0              # s
  triangulation:
    max_depth: 60.0             # m
    min_observations: 3
  static_init:
    automatic: true
    duration: 1.0               # s of still IMU data
