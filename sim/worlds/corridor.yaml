# A rectangular corridor loop, 20 m x 12 m outside and 2 m wide, around a 16 m x 8 m block:
# four right-angle corners outside, four convex corners on the block, two door openings
# (1.0 m wide, 1.2 m deep) and two alcoves (2.0 m x 0.6 m) in the outer wall.  No cylinders:
# the landmarks are the corners and door edges.  A Pioneer-like differential drive (wheel
# radius 0.0975 m, track 0.33 m, 500-tick encoders) follows the left wall (the block) at 1 m,
# turning left at each corner, for two laps and the first leg once more; a 360-degree lidar
# of 8 m range at 5 Hz.
twinslam_sim:
  ros__parameters:
    name: corridor
    start: [-6.0, -5.0, 0.0]
    duration_s: 360.0
    world:
      arena:
        x_length_m: 24.0
        y_length_m: 18.0
      walls:
        x_m: [-10.0, -3.0, -3.0, -2.0, -2.0, 10.0, 10.0, 10.6, 10.6, 10.0, 10.0, 4.0, 4.0, 3.0,
              3.0, -5.0, -5.0, -7.0, -7.0, -10.0,
              -8.0, 8.0, 8.0, -8.0]
        y_m: [-6.0, -6.0, -7.2, -7.2, -6.0, -6.0, -1.0, -1.0, 1.0, 1.0, 6.0, 6.0, 7.2, 7.2,
              6.0, 6.0, 6.6, 6.6, 6.0, 6.0,
              -4.0, -4.0, 4.0, 4.0]
        ring: [0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0, 0,
               1, 1, 1, 1]
    command:
      source: wall_following
      wall_following:
        speed_m_s: 0.4
        wall_distance_m: 1.0
        laps: 2
    robot:
      wheel_radius_m: 0.0975
      track_width_m: 0.33
      ticks_per_rev: 500
      collision_radius_m: 0.26
      lidar_mount: [0.0, 0.0, 0.0]
    lidar:
      beams: 360
      angle_min_rad: 0.0
      angle_increment_rad: 0.017453292519943295
      range_min_m: 0.1
      range_max_m: 8.0
      rate_hz: 5.0
    landmark_sensor:
      enabled: false
