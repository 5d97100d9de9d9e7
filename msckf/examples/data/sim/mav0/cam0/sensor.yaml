%YAML:1.0
# Rendered by msckf's sample_sequence (msckf::sim::zed_vga_cameras).
sensor_type: camera
comment: simulated ZED-like VGA camera
T_BS:
  cols: 4
  rows: 4
  data: [0.000000000000, -0.087155742748, 0.996194698092, 0.100000000000,
         -1.000000000000, 0.000000000000, 0.000000000000, 0.060000000000,
         0.000000000000, -0.996194698092, -0.087155742748, 0.000000000000,
         0.000000000000, 0.000000000000, 0.000000000000, 1.000000000000]
rate_hz: 10
resolution: [672, 376]
camera_model: pinhole
intrinsics: [349.8, 349.5, 334.6, 187.3]
distortion_model: radial-tangential
distortion_coefficients: [-0.17, 0.026, 0.0003, -0.0002]
