# Dataset parameters of the UTIAS MR.CLAM datasets (Leung, Halpern, Barfoot, Liu, IJRR 30(8),
# 2011), used unchanged for every robot: no per-robot tuning.
#
# How they were chosen: every number below was fitted on ONE robot of Dataset 6, robot 3 (the
# robot with the most landmark measurements, 4348), against its Vicon ground truth, and then
# applied as is to robots 1, 2, 4 and 5.  `python bench/mrclam_report.py` re-derives the fit
# (section "fit") and prints it next to these values; the rounding is to two significant digits.
#
# The robot-3 figures quoted in the comments below are those measured when each choice was made
# (with the report script of that time); the current figures of every robot are in the README.
#
# Node `mrclam`: the front-end models, loaded by
# twinslam.frontend.sources.mrclam.load_mrclam_params().
mrclam:
  ros__parameters:
    # Odometry latency: the logged commands lead the Vicon motion.  Fitted as the shift (10 ms
    # grid) that best matches the commanded rotation over 0.5 s windows with the Vicon heading
    # change (robot 3: 0.19 s; the other robots would give 0.20-0.25 s).  Velocity samples are
    # re-stamped t + latency before they reach the odometry; the alphas below are fitted after.
    odometry_latency_s: 0.19
    # Velocity motion model (VelocityNoise, Thrun et al. table 5.3 alphas, per odometry interval
    # of ~15 ms: the increment covariance is dt^2 diag(sigma_v^2, sigma_w^2) through the motion
    # Jacobian).  Fitted by maximum likelihood: over windows of W seconds the commanded forward
    # displacement and rotation are compared with the Vicon body-frame displacement, the
    # predicted error variance of a window is the sum over its intervals of dt^2 sigma^2 (what
    # the odometry accumulates), and the alphas minimise the Gaussian negative log-likelihood
    # (scipy Nelder-Mead).  The errors are correlated in time (the heading error grows with the
    # distance driven, a wheel-scale effect: a3 rises from ~0 at W = 1 s to ~1.9 at W = 10 s), so
    # a white-noise model fitted at the odometry's own scale is over-confident over the stretches
    # an estimator must bridge without landmarks.  W = 10 s is used; with the 1 s fit the EKF on
    # robot 3 had a median pose NEES of ~96.  lateral_std_m_s is the 1 s fit's RMS sideways
    # error per sqrt(sum dt^2) (at 10 s the sideways error is mostly the heading error's effect,
    # which the alphas already carry).  Logging gaps (up to ~1 s in Dataset 6) are bridged by
    # holding the last command; the model gives a gap a covariance of gap^2 sigma^2.
    motion:
      a1: 0.081
      a2: 0.34
      a3: 1.9
      a4: 0.99
      v_floor_m_s: 0.054
      w_floor_rad_s: 0.005  # the fit gives ~0; a small floor keeps a still robot's covariance PD
      lateral_std_m_s: 0.020
    # The camera's systematic range error (CameraModel): r_meas - r_true = r_meas (k0 + k2 b^2)
    # with b the measured bearing, fitted by robust (soft-L1) least squares on the residuals
    # against Vicon (misread barcodes, |bearing error| > 0.1 rad, left out).  Ranges read ~2 %
    # long on the optical axis and ~11 % short at the image edge (|b| ~ 0.5 rad): this bias is
    # where the "range errors over 0.5 m in 0.5-3 % of measurements" come from; corrected, the
    # fraction of range errors over 0.5 m drops to <= 0.2 % on every robot.
    # Pre-filter: none beyond the physical window below (the camera sees |b| < ~0.6 rad, ranges
    # 0.9-8.7 m; nothing real lies outside).  The remaining outliers -- misread barcodes whose
    # bearing is off by up to 3 rad -- are left to the back ends' association gates (they are
    # far outside any Mahalanobis gate; with known association the gate rejects them too).
    camera:
      range_scale_bias: 0.023
      range_scale_bias_per_rad2: -0.51
      max_abs_bearing_rad: 0.8
      min_range_m: 0.3
      max_range_m: 10.0
    # Measurement noise (RangeBearingNoise, sigma_r = range_std_m + range_std_per_m * r), from
    # the camera-corrected residuals against Vicon: (1) shape: the MAD spreads of 1 m range bins,
    # fitted by a weighted straight line (0.0094 m per m, no constant), bearing MAD spread
    # 0.0062 rad; (2) scale: the RMS of the residuals normalised by that shape (1.09 range, 1.57
    # bearing: the tails are heavier than a Gaussian's); (3) time correlation: the camera sees a
    # landmark ~4 times a second with nearly the same error (lag-1 correlation 0.69 range, 0.53
    # bearing), so the variance is multiplied by the AR(1) factor (1 + rho) / (1 - rho).
    measurement:
      range_std_m: 0.0
      range_std_per_m: 0.023
      bearing_std_rad: 0.0175
    # The start pose is the first Vicon pose (sub-millimetre accurate); a small prior keeps the
    # back ends from treating it as exact.
    initial:
      position_std_m: 0.01
      heading_std_rad: 0.01
    # Association gates (AssociationConfig), on the squared Mahalanobis distance: match below
    # match_gate_d2 = 16 (the front end's default), new landmark when beyond new_gate_d2 of
    # every mapped one, rejected in between; JCBB joint gate at 99.9 %.  `policy` is chosen per
    # run.  new_gate_d2 = 25 (default 100), chosen on robot 3 with the EKF: the landmarks stand
    # in clusters 0.18-0.28 m apart, within 10 sigma of each other at the 4-6 m the camera sees
    # them from, so with 100 a cluster's second and third landmark are never created (robot 3,
    # jcbb: 10 landmarks of 15, 76 % right); with 25 they are created when seen from closer by
    # (16 landmarks, 90 % right).  With known association the barcode's landmark must pass
    # match_gate_d2 too (GatedKnownPolicy): that rejects the misread barcodes.  No robust kernel
    # on the graph: the gates see every outlier this data has.
    association:
      match_gate_d2: 16.0
      new_gate_d2: 25.0
      jcbb_confidence: 0.999
      # JCBB's search is bounded by its node count (jcbb_max_nodes, 20 000); the wall-clock
      # bound is set out of reach so that a report's figures do not depend on how loaded the
      # machine is (with the default 50 ms, a busy machine cut some searches short)
      jcbb_max_time_s: 10.0
      # JCBB does not commit to a hypothesis that a rival explains about as well (JcbbPolicy,
      # "ambiguous hypotheses"): a pairing is dropped when another hypothesis with as many
      # pairings, within D2 + 4 of the best (likelihood ratio e^2 ~ 7.4, the careful rule 1's
      # margin), pairs the observation with a landmark more than 0.5 m away (rule 1's radius:
      # a cluster's own neighbours are rule 1's business).  Not a fitted figure, and not chosen
      # blind: a one-off diagnostic of robot 1 (graph + jcbb; the robot with the worst
      # association) showed why its map went wrong.  After 110 s without a landmark its heading
      # was 24 degrees off, and JCBB matched two landmarks of the south-west cluster to the
      # cluster 2.1 m east of it (joint D2 0.3 against 1.4 for the right pairs); the map and
      # the trajectory never recovered.  With the margin and radius 0 (every rival counts,
      # neighbours too) all five robots were run once with the report's back ends: robot 2's
      # graph went to 27 landmarks and ATE 1.61 m, robot 4's to 3.37 m (rejecting every frame in
      # which neighbours could swap starves the estimator).  With the 0.5 m radius every graph
      # figure improved or held except robot 2's landmark count (17 -> 18).  Those runs were
      # before the reader grouped one camera frame's detections into one sample; the README has
      # today's table.
      jcbb_ambiguity_margin_d2: 4.0
      jcbb_ambiguity_radius_m: 0.5
      # What a pairing must be worth (JcbbPolicy): the best hypothesis is the one of least
      # D2 + 16 per observation left unpaired, not the one with the most pairings, so a
      # pairing that raises the joint D2 by more than the match gate (given the others) is not
      # made.  Not fitted: the cost is match_gate_d2.  Not chosen blind either: a one-off
      # diagnostic of robot 1 (EKF + jcbb) showed the robot, 3 m uncertain after 110 s without
      # a landmark, seeing two landmarks of a row 0.18 m apart, one mapped and one not; JCBB
      # shifted the row by one place to pair both (joint D2 17.8, under the 4-dof gate 18.5)
      # rather than pair the mapped one with itself (D2 1.1), and the EKF's map and pose never
      # recovered (ATE 1.0 m).  Run once on all five robots with the report's back ends, it
      # changes only robot 1's and robot 4's figures (the README's table).  On robot 3 it
      # changes nothing.
      jcbb_unpaired_cost_d2: 16.0
    # Unknown association's careful rules (TentativePolicy around mahalanobis / jcbb; not used
    # with known association), each judged on robot 3 only:
    # - ambiguity: a match is dropped when an unclaimed landmark within ambiguity_radius_m =
    #   0.5 m of it (the clusters stand 0.18-0.28 m apart) is compatible too and within
    #   ambiguity_margin_d2 = 4 of it;
    # - side by side: an observation rejected next to a landmark another observation of the
    #   same frame matched is a new landmark when the two differ by d2 > distinct_d2 = 16
    #   against the per-frame noise frame_*.  Those are fitted on robot 3 (bench fit section,
    #   "per-frame noise"): the RMS of the difference of two measurements' residuals in one
    #   frame, per sqrt(2) (bearing, 0.0051 rad) and per sqrt(r_i^2 + r_k^2) (range, 0.0066 per
    #   m) -- a third to a half of one measurement's spread: what the two share (the pose's and
    #   the camera timing's error) cancels;
    # - rigid consistency: the matches of one frame must reproduce the distances between their
    #   landmarks in the map within rigid_tolerance_m + rigid_tolerance_per_m (r_i + r_k): set,
    #   not fitted (several times the per-frame noise; it changes no figure of robot 3);
    # - tentative landmarks: `confirmations` sightings before a landmark is created;
    # - no new landmark next to a mapped one: new_min_distance_m = 1.3, set from the arena and
    #   robot 3, not fitted to a figure: in Landmark_Groundtruth.dat the landmarks of one cluster
    #   stand 0.18-0.36 m apart and landmarks of different clusters at least 1.72 m apart, so a
    #   new landmark closer to a mapped one than 1.72 m less the estimate's position error is not
    #   the first of another cluster but the mapped one again (or its neighbour, which the side-
    #   by-side rule creates).  The error is the 95th percentile of the online position error on
    #   robot 3 with jcbb (EKF 0.42 m, graph 0.12 m; the larger), from a one-off diagnostic run
    #   of the report script's back ends, not a shipped command: 1.72 - 0.42 = 1.3 m.  It
    #   changes no jcbb figure of robot 3 (with mahalanobis the EKF's improves there: 32 -> 25
    #   landmarks, ATE 1.13 -> 0.53 m).  Not chosen blind: before this derivation 0.5, 1.0 and
    #   1.4 m were run on all five robots in one-off sweeps of the report's back ends (graph +
    #   jcbb: 0.5 m made robot 2 worse, 28 landmarks; 1.0 m gave 18, 17, 15, 19, 17; 1.4 m the
    #   same as 1.3 m).  With the EKF it is mixed: robot 2 43 -> 25 landmarks, robot 4 18 -> 25
    #   (the filter cannot undo the pose error that made it reject there).
    # Robot 3, graph + jcbb: without the rules 16 landmarks, 90 % right, ATE 0.12 m; with them
    # 15 landmarks, 99.7 % right, ATE 0.075 m (known association 0.068 m).  confirmations 3
    # (2 s window, 0.15 m radius) or 2 (5 s, 0.3 m) gave 87 % right and ATE 0.18 m there (a
    # landmark held back is an update missed while the pose is uncertain), so confirmations = 1.
    # new_gate_d2 (above) was kept at 25: with the rules, 50 and 100 give robot 3 the same
    # figures within 0.1 %.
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

# Node `mrclam_backends`: the back ends' options for this dataset (EkfConfig / GraphConfig
# fields), read by `twinslam run --mrclam` and bench/mrclam_report.py.
# ekf.jacobians = first_estimates: the first-estimates Jacobian EKF (FEJ-EKF, Huang, Mourikis &
# Roumeliotis, IJRR 2010).  The textbook EKF linearises each landmark at a different estimate
# every time and gains information about the map's global heading that range-bearing data
# never carries: on robot 2, after its first long stretch without landmarks, `twinslam run
# --mrclam DIR --robot 2` with ekf.jacobians = current ends at ATE 0.82 m and median pose NEES
# 95 (first_estimates: 0.38 m, 4.4).  Chosen on robot 3 against the alternatives, with the
# report script of that time (the textbook EKF as a one-off run of it at ekf.iterations 1):
# known association ATE 0.189 m and median NEES 1.16 (FEJ) against 0.325 m / 5.80 (textbook EKF)
# and 0.307 m / 5.11 (iterated EKF, 4 linearisations per frame); jcbb with the careful rules
# 0.183 m against 0.233 m and 0.206 m.  FEJ linearises once (ekf.iterations stays 1), so it
# also costs less than the iterated update.
# ekf.jacobians = observability_constrained: the OC-EKF of the same paper (ekf/slam.py,
# EkfConfig.jacobians), which propagates as FEJ does and keeps FEJ's unobservable directions but
# takes each measurement Jacobian as close to the current estimate as they allow: FEJ's
# linearisation error, where a landmark's first estimate was poor, without its inconsistency.
# On robot 3 the two are the same (known association ATE 0.190 m against 0.192 m, median NEES
# 1.11 against 1.12; jcbb 0.186 m against 0.187 m).  Not chosen blind: after robot 4's EKF
# with jcbb ended at 0.875 m (1.8x its known-association run), both were run once on all five
# robots with the report's back ends and the jcbb cost above: robot 4's jcbb run 0.875 ->
# 0.537 m but its known-association run 0.485 -> 0.616 m; robot 1's jcbb run 0.477 m and 87.0 %
# right with FEJ, 0.499 m and 93.8 % with OC; robots 2, 3 and 5 within 0.015 m.
# ekf.ambiguous = mixture (EkfConfig.ambiguous): with unknown association the careful rule 1
# rejects an observation it cannot tell between a cluster's neighbours (0.18-0.36 m apart, seen
# from 4-6 m); the EKF has no smoother to place it later, so it updates with the
# likelihood-weighted mixture of its updates with each neighbour, collapsed to one Gaussian.
# Its gate and radius are rule 1's (match_gate_d2 16, ambiguity_radius_m 0.5).  The gate's reach
# is bounded by careful.new_min_distance_m, 1.3 m, for the same reason: landmarks of different
# clusters stand at least 1.72 m apart and the pose can be 0.42 m off, so an observation whose
# gate reaches farther could be of a cluster the map does not have yet.  Not chosen blind: a
# one-off diagnostic of robot 1 (EKF + jcbb) showed the filter holding back half its
# observations (787 of 1534), and with known association on only the ones it kept it ended at
# 2x its known-association ATE.  The mixture without a reach bound was run once on robots 1 and
# 4 with the report's back ends: robot 1 0.32 -> 0.20 m, but robot 4 3.43 m and 31 landmarks
# (1.5 m off after a long stretch without landmarks, it gave observations of a cluster not yet
# mapped to one 6 m away); a 1.0 m bound gave 0.25 and 0.38 m, 1.5 m 0.21 m and 85.6 % right
# on robot 1.  Then 1.3 m was derived as above and run once on all five robots:
# jcbb ATE 0.32 -> 0.21, 0.35 -> 0.33, 0.19 -> 0.17, 0.60 -> 0.42, 0.33 -> 0.33 m.  The graph
# does not use it (its batch smoother re-associates instead), nor does known association.
# ekf.ambiguous_*_variance_scale and graph.batch_reassociation_*_variance_scale: which landmark a
# measurement came from is judged on that one measurement's spread.  The measurement noise above
# carries the AR(1) factor (1 + rho) / (1 - rho) so that ~4 sightings a second with nearly the
# same error do not count as 4 independent ones when they are fused; a test of where one
# measurement came from asks how far it lies from each candidate, and its own error spread is
# the uninflated one.  So the EKF's mixture weights and the graph's batch test (placement and
# re-check) take the variances times (1 - rho) / (1 + rho): range 0.31 / 1.69 and bearing
# 0.47 / 1.53 with robot 3's correlations, printed by the report's fit section as 0.186 and
# 0.310, shipped as 0.19 and 0.31.  The updates, the factors and the EKF's choice of candidates
# keep the inflated noise.  Not fitted to a figure, and not chosen blind: robot 1 missed the
# 1.5x unknown-association ratio with both back ends (EKF 0.211 m, graph 0.111 m, against
# 0.139 and 0.071 m known).  The online policy's gates are left inflated: with one
# measurement's spread there (a one-off run of the EKF + jcbb pass on all five robots), robot 2
# made 21 landmarks (89.7 % right) and robot 4 ended at 1.42 m, median NEES 20: the policy
# judges on a belief that may be far off after a long stretch without landmarks, and its gates
# are also the new-landmark and outlier tests.  The report's jcbb passes before and after
# (653912b, 4aaa4e3): EKF 0.211 -> 0.192, 0.329 -> 0.329, 0.165 -> 0.165, 0.425 -> 0.320,
# 0.327 -> 0.330 m; graph 0.111 -> 0.087, 0.143 -> 0.153, 0.070 -> 0.073, 0.280 -> 0.291,
# 0.323 -> 0.341 m, right 99.4 -> 97.5, 99.4 -> 95.3, 99.7 -> 99.8, 94.5 -> 94.7,
# 99.5 -> 99.3 %.
# keyframes: the ~67 Hz odometry steps are composed into one predict per 100 ms (or 5 cm / 0.05
# rad) and at every camera frame: exact in the mean, first order in the covariance (the EKF
# predict's own linearisation); the EKF then predicts ~10 000 times a run instead of ~60 000.
# graph.batch_range_scale_std: the batch smoother estimates one range scale per run (every range
# (1 + s) times the true one, prior s ~ N(0, 0.05^2); graph/calibration.py).  The camera-bias
# model above was fitted on robot 3's camera and cannot know another camera's scale; on robot 3
# the smoother finds s = -0.3 % (its map 0.024 -> 0.031 m after the rigid fit, ATE 0.068 ->
# 0.066 m).  Turned on after robot 2's map kept a 0.106 m error with known association: there it
# finds s = +3.3 % and the map error drops to 0.024 m.  The prior's 5 % is the spread one
# expects of a camera ranging from apparent size, not a fitted figure.  iSAM2 (the online
# graph) and the EKF are unchanged.
# graph.batch_reassociation_gate_d2 (figures below from before the reader grouped one camera
# frame's detections into one sample): with unknown association the policy rejects about half of
# the observations online (robot 1, graph + jcbb: 817 of 1519), because at that moment the pose
# cannot tell a cluster's neighbours apart.  The batch smoother offers them again at its
# solution (graph/reassociation.py): an observation is placed with a landmark when it passes the
# same match gate as online (d2 < 16, with the relative pose-landmark covariance) and every
# other landmark is worse by the careful rule 1's margin (4).  Not fitted: the gate and margin
# are the association's own.  One round (place, solve once more) -- chosen after one all-robot
# run of the report's back ends with rounds until nothing more was placed: later rounds placed a
# trickle (robot 2: 240 observations in the first round, 133 more in 20 more rounds, 139 s of
# batch time) and moved robot 4 the wrong way (ATE 0.335 m, 91.7 % right, against 0.309 m and
# 93.7 % with one round).  Not used with known association (the barcode names the landmark).
# graph.batch_recheck_matches: the online matches get the same test at the first batch solution;
# one whose own landmark is not the clear best there is taken out and held with the rejected
# ones (graph/reassociation.py, "Matches judged again").  Not fitted: the gate and margin are the
# re-association's.  Not chosen blind: a one-off diagnostic of robot 1 (graph + jcbb) found that
# all 43 of its wrong online matches, and 228 of its 688 right ones, had a rival within the
# margin at the solution; the same test then ran once on all five robots with the report's
# back ends: graph + jcbb ATE 0.116 -> 0.111, 0.176 -> 0.143, 0.069 -> 0.070, 0.311 -> 0.280,
# 0.319 -> 0.323 m; right 94.9 -> 99.4, 99.1 -> 99.4, 99.6 -> 99.7, 93.6 -> 94.5, 99.0 -> 99.5 %.
# Otherwise the graph keeps its defaults (QR elimination, no robust kernel:
# the association gates see the outliers; Huber or Cauchy at 3 sigma changed nothing on robot 3).
mrclam_backends:
  ros__parameters:
    ekf:
      jacobians: observability_constrained
      ambiguous: mixture
      ambiguous_gate_d2: 16.0
      ambiguous_radius_m: 0.5
      ambiguous_max_extent_m: 1.3
      ambiguous_range_variance_scale: 0.19
      ambiguous_bearing_variance_scale: 0.31
    graph:
      batch_range_scale_std: 0.05
      batch_reassociation_gate_d2: 16.0
      batch_recheck_matches: true
      batch_reassociation_range_variance_scale: 0.19
      batch_reassociation_bearing_variance_scale: 0.31
    keyframes:
      enabled: true
      max_distance_m: 0.05
      max_rotation_rad: 0.05
      max_interval_s: 0.1
