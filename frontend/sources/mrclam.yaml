# The run-configuration overlay recommended for the UTIAS MR.CLAM datasets (Leung, Halpern,
# Barfoot, Liu, IJRR 30(8), 2011), the same for every robot and dataset.  Layered beneath a run's
# own options: a value given in a config file or on the command line wins, and the run's saved
# config.yaml holds every value, so it reproduces the run on its own.
#
# Development data: every fitted value below was fitted on Dataset 6, robot 3, against its Vicon
# ground truth; the other robots and datasets judge them.  `python bench/mrclam_report.py`
# re-derives the fit; docs/mrclam.md gives how each value was chosen and what it measured.
twinslam:
  ros__parameters:
    sensor: fake
    # the start pose is the first Vicon pose
    initial_std: [0.01, 0.01, 0.01]
    conditioning:
      # the camera's range error r_meas - r_true = r_meas (k0 + k2 b^2), fitted robustly
      range_scale_bias: 0.023
      range_scale_bias_per_rad2: -0.51
      # the physical window of the camera
      max_abs_bearing_rad: 0.8
      min_range_m: 0.3
      max_range_m: 10.0
      # the logged velocity commands lead the motion by this much
      odometry_latency_s: 0.19
    noise:
      # velocity motion model (Thrun et al. table 5.3), maximum likelihood over 10 s windows
      velocity:
        a1: 0.081
        a2: 0.34
        a3: 1.9
        a4: 0.99
        v_floor_m_s: 0.054
        w_floor_rad_s: 0.005
        lateral_std_m_s: 0.020
      # range-bearing noise with the AR(1) factor (1 + rho) / (1 - rho) for the camera's
      # time-correlated errors (rho 0.69 range, 0.53 bearing); one measurement's own spread is
      # the fraction (1 - rho) / (1 + rho) of it
      landmark:
        range_std_m: 0.0
        range_std_per_m: 0.023
        bearing_std_rad: 0.0175
        single_range_variance_fraction: 0.19
        single_bearing_variance_fraction: 0.31
    association:
      # the barcodes identify the landmarks; misread barcodes are gated out
      policy: known
      known_gate_d2: 16.0
      match_gate_d2: 16.0
      # landmarks stand in clusters 0.18-0.28 m apart: a second landmark of a cluster is created
      # beyond d2 = 25 of every mapped one
      new_gate_d2: 25.0
      jcbb_confidence: 0.999
      jcbb_ambiguity_margin_d2: 4.0
      jcbb_ambiguity_radius_m: 0.5
      jcbb_unpaired_cost_d2: 16.0
      # careful rules of unknown association (TentativePolicy)
      careful:
        enabled: true
        ambiguity_margin_d2: 4.0
        ambiguity_radius_m: 0.5
        distinct_d2: 16.0
        confirmations: 1
        window_s: 2.0
        candidate_radius_m: 0.15
        frame_range_std_per_m: 0.0066
        frame_bearing_std_rad: 0.0051
        rigid_tolerance_m: 0.3
        rigid_tolerance_per_m: 0.05
        new_min_distance_m: 1.3
    ekf:
      jacobians: observability_constrained
      # no merging of landmarks mapped twice: the landmarks of a cluster stand 0.18-0.36 m
      # apart, within the spread of their estimates, where the joint test of two estimates
      # (frontend/association/duplicates.py) cannot tell two landmarks from one, and the careful
      # rules' new_min_distance_m already keeps a landmark from being mapped twice
      merge_gate_d2: null
      ambiguous: mixture
      ambiguous_gate_d2: 16.0
      ambiguous_radius_m: 0.5
      ambiguous_max_extent_m: 1.3
    graph:
      batch_range_scale_std: 0.05
      batch_reassociation_gate_d2: 16.0
      batch_recheck_matches: true
    keyframes:
      enabled: true
      max_distance_m: 0.05
      max_rotation_rad: 0.05
      max_interval_s: 0.1
