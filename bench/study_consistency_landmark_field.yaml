# The landmark_field half of study_consistency.yaml (the same runs and run ids, so that both
# studies can share one --out folder).
#   twinslam study bench/study_consistency_landmark_field.yaml --out results/study_consistency
name: study_consistency_landmark_field
base:
  sensor: lidar
  association: {policy: mahalanobis}
  backends: [odometry, ekf, graph]
  batch: false
seeds: {start: 0, stop: 200}
grid:
  source.world: [landmark_field]
