# The landmark_field half of study_consistency.yaml (the same runs and run ids, so that both
# studies can share one --out folder).
#   twinslam study bench/study_consistency_landmark_field.yaml --out results/study_consistency
name: study_consistency_landmark_field
base:
  sensor: lidar
  association: {policy: mahalanobis}
  backends: [odometry, ekf, graph]
  batch: false
  # The simulated robot starts exactly at the world's start pose; a Monte Carlo consistency
  # test needs the estimators' prior on it to describe that start error (Bar-Shalom, Li &
  # Kirubarajan 2001, sec. 5.4.2): a wider prior stays in every later covariance along the
  # unobservable directions (global position and heading) while the errors do not have it.
  initial_std: [1.0e-6, 1.0e-6, 1.0e-6]
  # The fewest-beam cylinders' range errors are shared by successive sightings unless their
  # radius is fitted to the points with the beam span as its prior.
  detector: {radius_prior_fit: true}
  # A robot at rest sees every cylinder the same way in every scan: one sighting, not 40
  # repeats of its errors (frontend/at_rest.py).
  at_rest: {skip: true}
seeds: {start: 0, stop: 200}
grid:
  source.world: [landmark_field]
