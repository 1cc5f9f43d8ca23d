# A sparse hall, 12 m x 8 m, with 10 cylinders (r 0.05-0.09 m): seven along the bottom of the
# loop, one on its right side and two at the middle of the top.  The robot drives a 10 m x 6 m
# rectangle twice at 0.2 m/s (64 m); with the 3.5 m sensors both top corners of the loop see
# no cylinder for 2-3 m, after which the robot passes a cylinder 0.35-0.45 m to its side, and
# on the second lap it returns to mapped ground.
twinslam_sim:
  ros__parameters:
    name: sparse_hall
    start: [-5.0, -3.0, 0.0]
    duration_s: 345.0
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
