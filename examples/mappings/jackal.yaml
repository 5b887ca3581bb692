# Clearpath Jackal (jackal_test2.bag): IMU gyro and tilt, wheel odometry as the command.
# Declared envelopes: a tilt limit and the base's speed limits (the range gate's envelope).
rate_hz: 50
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
  envelope: [[-0.5, 0.5], [-0.5, 0.5], [-1.05, -0.85]]
- names: [odom_vx, odom_wz]
  topic: /jackal_velocity_controller/odom
  fields: [twist.twist.linear.x, twist.twist.angular.z]
  kind: command
  group: base
  envelope: [[-2.0, 2.0], [-4.0, 4.0]]
