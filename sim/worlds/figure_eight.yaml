# A long figure of eight in a 16 m x 6 m hall, driven twice at 0.2 m/s: two 4 m legs at the
# ends of the hall, where the 8 cylinders (r 0.05-0.08 m) stand, joined by two 12.6 m diagonals
# that cross in the empty middle.  With the 3.5 m sensors each diagonal has several metres
# without a landmark; each end is re-entered from the other side after it, past a cylinder
# 0.4-0.5 m from the path, and the whole eight is driven again.
twinslam_sim:
  ros__parameters:
    name: figure_eight
    start: [-6.0, -2.0, 1.5707963267948966]
    duration_s: 360.0
    world:
      arena:
        x_length_m: 16.0
        y_length_m: 6.0
      cylinders:
        x_m: [-6.45, -7.3, -5.1, -5.5, 6.4, 7.3, 5.2, 5.6]
        y_m: [0.3, -2.6, 1.2, -2.65, -0.4, 2.6, -1.0, 2.65]
        radius_m: [0.06, 0.08, 0.05, 0.07, 0.06, 0.08, 0.05, 0.07]
    command:
      source: waypoints
      waypoints:
        x_m: [-6.0, 6.0, 6.0, -6.0]
        y_m: [2.0, -2.0, 2.0, -2.0]
        speed_m_s: 0.2
        laps: 2
    landmark_sensor:
      max_range_m: 3.5
