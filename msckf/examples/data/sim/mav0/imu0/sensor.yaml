%YAML:1.0
sensor_type: imu
comment: simulated IMU
rate_hz: 200
gyroscope_noise_density: 0.000014142135623730951
accelerometer_noise_density: 0.0001414213562373095
