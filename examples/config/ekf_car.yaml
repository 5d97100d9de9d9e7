# The EKF of the paper's car, in robot_localization's format (ekf-fusion loads it unchanged;
# robot_localization's ekf_node would too, with the `ekf_fusion` section removed). Used by
# full-stack-sim and ev-drive; see docs/apps.md and docs/ekf-fusion.md ("Recipe: a car with
# wheels, VIO and an IMU").
#
# State order of every *_config: x y z roll pitch yaw vx vy vz vroll vpitch vyaw ax ay az.
ekf_filter_node:
  ros__parameters:
    frequency: 50.0
    # A sensor silent this long lets the filter predict on its own (s).
    sensor_timeout: 0.1
    # The car drives on a flat floor: z, roll, pitch and their rates are held at zero.
    two_d_mode: true
    world_frame: odom
    odom_frame: odom
    base_link_frame: base_link
    # VIO poses arrive a frame's processing time late: roll back and replay (s of history).
    smooth_lagged_data: true
    history_length: 1.0
    gravitational_acceleration: 9.80665

    # Wheel odometry (wheel-odom, 200 Hz): forward speed, the no-side-slip constraint v_y = 0
    # and the yaw rate, with the odometer's own covariance. The gate refuses a twist more than
    # 6 standard deviations from the estimate: a slipping wheel while VIO and the gyro agree.
    odom0: /wheel/odometry
    odom0_config: [false, false, false, false, false, false,
                   true,  true,  false, false, false, true,
                   false, false, false]
    odom0_twist_rejection_threshold: 6.0

    # VIO pose (msckf, 20 Hz) in the VIO's world frame `vio_odom`: x, y and yaw. The MSCKF
    # starts with the car at rest at odom's origin, so `vio_odom` = `odom` (static transform
    # below); a VIO started elsewhere only needs that transform changed.
    pose0: /vio/pose
    pose0_config: [true,  true,  false, false, false, true,
                   false, false, false, false, false, false,
                   false, false, false]
    pose0_rejection_threshold: 10.0

    # VIO velocity in base_link (msckf, 20 Hz).
    twist0: /vio/twist
    twist0_config: [false, false, false, false, false, false,
                    true,  true,  false, false, false, false,
                    false, false, false]
    twist0_rejection_threshold: 8.0

    # IMU (SBG Ellipse2-N, 100 Hz): the yaw rate. It gives no absolute heading without GNSS or
    # a magnetometer, and its acceleration adds nothing the wheels and VIO do not give.
    imu0: /imu/data
    imu0_config: [false, false, false, false, false, false,
                  false, false, false, false, false, true,
                  false, false, false]
    imu0_remove_gravitational_acceleration: true
    # A yaw rate more than 10 standard deviations from the estimate (about 0.4 rad/s here) is
    # a glitch: fused, one reading would turn the heading by a quarter radian.
    imu0_twist_rejection_threshold: 10.0

    process_noise_covariance: [0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                              0.0, 0.05, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                              0.0, 0.0, 0.06, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                              0.0, 0.0, 0.0, 0.03, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                              0.0, 0.0, 0.0, 0.0, 0.03, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                              0.0, 0.0, 0.0, 0.0, 0.0, 0.06, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                              0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.025, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                              0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.025, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                              0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.04, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                              0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.0, 0.0,
                              0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0, 0.0, 0.0,
                              0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.02, 0.0, 0.0, 0.0,
                              0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0,
                              0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.0,
                              0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.015]
    # The car starts at rest at odom's origin: the pose is known.
    initial_estimate_covariance: [1e-06, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                 0.0, 1e-06, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                 0.0, 0.0, 1e-06, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                 0.0, 0.0, 0.0, 1e-06, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                 0.0, 0.0, 0.0, 0.0, 1e-06, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                 0.0, 0.0, 0.0, 0.0, 0.0, 1e-06, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0001, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0001, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0001, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0,
                                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0001, 0.0, 0.0, 0.0, 0.0, 0.0,
                                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0001, 0.0, 0.0, 0.0, 0.0,
                                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0001, 0.0, 0.0, 0.0,
                                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.0, 0.0,
                                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01, 0.0,
                                 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.0, 0.01]

# evkit's extra section: what ROS takes from tf.
ekf_fusion:
  static_transforms:
    - parent: base_link
      child: imu_link
      translation: [0.0, 0.0, 0.0]
      rpy: [0.0, 0.0, 0.0]
    - parent: odom
      child: vio_odom
      translation: [0.0, 0.0, 0.0]
      rpy: [0.0, 0.0, 0.0]
  sensor_frames:
    imu0: imu_link
  reference_frames:
    pose0: vio_odom
  history_capacity: 1024
  # Physical limits (robot_localization has none): a message beyond them is refused, not fused.
  # The car drives at most 1 m/s; the limits are far above anything it or a working sensor does.
  plausibility:
    odom0: {max_speed: 10.0, max_angular_rate: 5.0}
    pose0: {max_position_jump: 10.0}
    twist0: {max_speed: 10.0}
    imu0: default
