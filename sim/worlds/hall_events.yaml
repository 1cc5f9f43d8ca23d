# The sparse hall (sparse_hall.yaml) with three unmodelled events: a slippery patch of floor on
# the right side of the loop (the left wheel loses 4 % of its motion, the right one 2 %, so
# the robot turns and slows without its odometry knowing), a bump (shoved 5 cm sideways and
# turned 0.05 rad) on the bottom side in the first lap, and a short kidnap (carried 0.3 m and
# turned 0.2 rad) near the top right corner of the loop in the second lap.  The simulator
# records each in ground truth and in the recording's metadata (``events``).
twinslam_sim:
  ros__parameters:
    name: hall_events
    start: [-5.0, -3.0, 0.0]
    duration_s: 360.0
    world:
      arena:
        x_length_m: 12.0
        y_length_m: 8.0
      cylinders:
        x_m: [-4.5, -3.2, -1.5, 0.5, 2.0, -0.5, 0.4, 4.0, 5.45, 3.1]
        y_m: [-2.6, -3.6, -3.45, -2.0, -3.5, 2.55, 3.6, -3.45, -1.5, -2.4]
        radius_m: [0.06, 0.08, 0.05, 0.07, 0.09, 0.05, 0.06, 0.07, 0.05, 0.08]
    command:
      source: waypoints
      waypoints:
        x_m: [5.0, 5.0, -5.0, -5.0]
        y_m: [-3.0, 3.0, 3.0, -3.0]
        speed_m_s: 0.2
        laps: 2
    landmark_sensor:
      max_range_m: 3.5
    events:
      slip_patches:
        x_min_m: [4.5]
        x_max_m: [5.5]
        y_min_m: [-0.8]
        y_max_m: [0.4]
        left_loss: [0.04]
        right_loss: [0.02]
      displacements:
        time_s: [30.0, 265.0]
        dx_m: [-0.05, 0.2]
        dy_m: [0.0, -0.22]
        dtheta_rad: [0.05, -0.2]
        kind: [bump, kidnap]
