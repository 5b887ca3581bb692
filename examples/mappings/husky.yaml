# Clearpath Husky (husky_test1.bag): IMU at 30 Hz and odometry at 10 Hz, monitored at 10 Hz.
# Declared envelopes: the tilt (IMU mounted with gravity along -y), the gyro's full scale and the
# base's speed limits.
rate_hz: 10
max_gap_ms: 250
gyro_range: 34.9  # the IMU's full scale (2000 deg/s): the gyro's declared envelope
observation:
- names: gyro_{axis}
  topic: /imu/data
  field: angular_velocity
  group: imu
  unit: rad/s
- names: grav_{axis}
  topic: /imu/data
  field: orientation
  convert: gravity_from_quat_xyzw
  group: imu
  envelope: [[-0.5, 0.5], [-1.05, -0.85], [-0.5, 0.5]]  # this IMU is mounted with gravity along -y
- names: [odom_vx, odom_wz]
  topic: /husky_velocity_controller/odom
  fields: [twist.twist.linear.x, twist.twist.angular.z]
  kind: command
  group: base
  envelope: [[-1.5, 1.5], [-3.0, 3.0]]
