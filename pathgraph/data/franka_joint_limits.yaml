# Franka Emika Panda: the published joint limits, as a MoveIt joint_limits.yaml (with the MoveIt 2 /
# ros2_control effort and position keys). Sources: libfranka include/franka/rate_limiting.h
# (kMaxJointVelocity, kMaxJointAcceleration, kMaxJointJerk, kMaxTorque) and Franka's "Robot and interface
# specifications" page (the same figures; joint position ranges from the same page).
#   Robot.from_urdf("panda.urdf", joint_limits=pathgraph.geometry.robot.FRANKA_JOINT_LIMITS)
#   pathgraph build --robot panda.urdf --joint-limits pathgraph/data/franka_joint_limits.yaml ...
# The finger joints are listed as franka_description's file lists them; a model that locks or fixes them
# (example-robot-data's Panda, MotionBenchMaker's URDF) ignores them.
# MoveIt scales requests by the two default_*_scaling_factor keys; pathgraph ignores them (plans at the limits).
default_velocity_scaling_factor: 1.0
default_acceleration_scaling_factor: 1.0
joint_limits:
  panda_joint1:
    has_position_limits: true
    min_position: -2.8973
    max_position: 2.8973
    has_velocity_limits: true
    max_velocity: 2.175
    has_acceleration_limits: true
    max_acceleration: 15.0
    has_jerk_limits: true
    max_jerk: 7500.0
    has_effort_limits: true
    max_effort: 87.0
  panda_joint2:
    has_position_limits: true
    min_position: -1.7628
    max_position: 1.7628
    has_velocity_limits: true
    max_velocity: 2.175
    has_acceleration_limits: true
    max_acceleration: 7.5
    has_jerk_limits: true
    max_jerk: 3750.0
    has_effort_limits: true
    max_effort: 87.0
  panda_joint3:
    has_position_limits: true
    min_position: -2.8973
    max_position: 2.8973
    has_velocity_limits: true
    max_velocity: 2.175
    has_acceleration_limits: true
    max_acceleration: 10.0
    has_jerk_limits: true
    max_jerk: 5000.0
    has_effort_limits: true
    max_effort: 87.0
  panda_joint4:
    has_position_limits: true
    min_position: -3.0718
    max_position: -0.0698
    has_velocity_limits: true
    max_velocity: 2.175
    has_acceleration_limits: true
    max_acceleration: 12.5
    has_jerk_limits: true
    max_jerk: 6250.0
    has_effort_limits: true
    max_effort: 87.0
  panda_joint5:
    has_position_limits: true
    min_position: -2.8973
    max_position: 2.8973
    has_velocity_limits: true
    max_velocity: 2.61
    has_acceleration_limits: true
    max_acceleration: 15.0
    has_jerk_limits: true
    max_jerk: 7500.0
    has_effort_limits: true
    max_effort: 12.0
  panda_joint6:
    has_position_limits: true
    min_position: -0.0175
    max_position: 3.7525
    has_velocity_limits: true
    max_velocity: 2.61
    has_acceleration_limits: true
    max_acceleration: 20.0
    has_jerk_limits: true
    max_jerk: 10000.0
    has_effort_limits: true
    max_effort: 12.0
  panda_joint7:
    has_position_limits: true
    min_position: -2.8973
    max_position: 2.8973
    has_velocity_limits: true
    max_velocity: 2.61
    has_acceleration_limits: true
    max_acceleration: 20.0
    has_jerk_limits: true
    max_jerk: 10000.0
    has_effort_limits: true
    max_effort: 12.0
  panda_finger_joint1:
    has_velocity_limits: true
    max_velocity: 0.2
    has_acceleration_limits: false
    max_acceleration: 0
  panda_finger_joint2:
    has_velocity_limits: true
    max_velocity: 0.2
    has_acceleration_limits: false
    max_acceleration: 0
