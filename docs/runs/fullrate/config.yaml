profile: fullrate
seed: 0
workers: 2
parallel:
  backend: local
  scheduler: ''
  max_in_flight: 0
  allowed_failures: 3
  connect_timeout_s: 10.0
  train_resources: ''
output_root: /work/main/runs
run_id: ''
data:
  source: twin
  root: /work/main/data/twin/fullrate
  sessions:
  - '2012-05-26'
  - '2012-08-04'
  train_session: ''
robot:
  min_return_range: 2.5
decode:
  scan_stride: 1
  max_scans: 0
  on_bad_scan: skip
detect:
  method: spl
  window_m: 1.5
  max_window_scans: 12
  extent: disc
  max_range: 30.0
  square_m: 30.0
  polex_voxel: 0.2
  polex_height: 5.0
  polex_floor: -0.5
  polex_occupied: 0.05
  polex_max_width: 7
  polex_free_length: 0.5
  polex_min_score: 0.6
  polex_min_height: 1.0
  polex_shift_sigma: 0.2
  voxel: 0.1
  ground_cell: 0.5
  band_low: 0.3
  band_high: 2.2
  max_core_width: 0.8
  ring_gap: 0.1
  free_ring: 0.5
  max_ring_cells: 1
  min_run: 0.8
  min_height: 1.95
  canopy_low: 1.6
  canopy_high: 8.0
  canopy_inner: 0.6
  canopy_ring: 2.5
  canopy_sectors: 16
  max_canopy_sectors: 5
  max_crown_cells: 40
  max_canopied_share: 0.5
  min_points: 3
  fit_high: 1.5
  radius_min: 0.02
  radius_max: 0.5
  score_threshold: 0.3
  map_merge_radius: 0.5
  map_min_support: 2
  map_min_score: 0.4
  reference_map: ''
track:
  gate_base: 0.5
  gate_per_metre: 0.02
  min_hits: 3
  max_misses: 5
  merge_distance: 0.3
  weight_min_range: 2.0
  max_range: 30.0
  cut_margin: 0.1
  spl_max_points: 10
  view_spacing_m: 2.4
  match_radius: 1.0
  gt_radius: 1.0
image:
  radius: 3.0
  rows: 80
  cols: 360
  encoding: max_height
  theta_ref: world
  z_max: 8.0
  ground: track
  ground_quantile: 0.25
  below_ground: 0.25
  count_max: 32
train:
  methods:
  - sl
  - cl
  - random
  - raw
  seeds: 3
  epochs: 120
  patience: 30
  validate_every: 2
  validation_share: 0.15
  unseen_share: 0.15
  validation_queries: 5
  split: track
  region_share: 0.3
  region_block_m: 100.0
  region_buffer_m: 0.0
  session: ''
  sl_head: cosine
  sl_scale: 14.285714285714286
  batch_tracks: 32
  lr: 0.001
  weight_decay: 0.0
  temperature: 0.07
  supcon_views: 4
  embedding_dim: 128
  widths:
  - 16
  - 32
  - 64
  - 128
  min_track_observations: 2
  augment_shift_deg: 3
  augment_dropout: 0.1
  device: auto
  amp: true
  threads: 1
  eval_batch: 64
evaluate:
  methods: []
  baselines:
  - fourier
  - ringkey
  - fpfh
  extra_descriptors: []
  range_edges:
  - 5.0
  - 10.0
  ks:
  - 1
  - 5
  - 10
  curve_k: 25
  n_seeds: 5
  database_size: 0
  extra_database_sizes:
  - 359
  bootstrap: 1000
  min_queries: 20
  query_sets:
  - spl
  - all
  - bands
  point_edges:
  - 10
  - 30
  - 100
  - 300
  grid_range_edges:
  - 5.0
  - 10.0
  - 15.0
  - 20.0
  - 25.0
  ci: 0.95
  examples: 6
  fpfh_radius: 0.0
  fpfh_max_nn: 100
  fpfh_normal_radius: 0.5
  fpfh_normal_max_nn: 30
sweep:
  distances_m:
  - 3.0
  - 5.0
  - 7.5
  - 10.0
  - 15.0
  - 20.0
  - 25.0
  - 30.0
  bearings: 4
  candidate_bearings: 72
  clearance_m: 1.0
  max_landmarks: 0
  effective_share: 0.5
  neighbourhood_m: 4.0
  occluder_kept_shares:
  - 0.3
  - 0.1
  - 0.03
  - 0.01
  occluder_bearings: 1
  occluder_gap_m: 3.5
  point_edges:
  - 5
  - 10
  - 30
localize:
  stride_m: 20.0
  window: 1
  window_m: 0.0
  odometry_translation: 0.02
  odometry_yaw_deg_per_m: 0.1
  top_k: 5
  inlier_m: 1.0
  min_inliers: 3
  max_hypotheses: 20000
  success_m:
  - 0.5
  - 1.0
  - 2.0
  draws: 0
  geometry: true
  map_verified: true
  two_pole: true
  views:
  - all
  - spl
twin:
  pole_map: ''
  path_map: ''
  path_start: 0
  path_length: 3250
  scan_stride: 1
  max_scans: 0
  speed_mps: 1.2
  speed_variation: 0.15
  pitch_osc_deg: 1.0
  roll_osc_deg: 0.4
  osc_period_s: 2.5
  heading_smoothing_m: 3.0
  gt_noise_m: 0.03
  gt_noise_yaw_deg: 0.1
  reverse_fraction:
  - 0.0
  - 0.4
  lateral_offset_m:
  - 0.0
  - 0.6
  session_route:
  - ''
  pole_change_fraction:
  - 0.0
  - 0.04
  foliage_scale:
  - 0.9
  - 1.1
  foliage_density:
  - 0.75
  - 1.0
  car_density:
  - 4.0
  pedestrian_density:
  - 3.0
  ground_loss_share:
  - 0.25
  ground_loss_patch_m: 1.0
  foliage_transmission: 0.5
  corridor_m: 80.0
  building_density: 3.0
  building_setback_m: 9.0
  tree_density: 20.0
  branches_per_tree: 0
  bush_density: 20.0
  wall_density: 2.0
  fence_density: 1.5
  bench_density: 1.5
  bike_rack_density: 0.6
  path_clearance_m: 1.8
  pole_clearance_m: 0.8
  terrain_cell_m: 1.0
  terrain_roughness_m: 0.04
  terrain_relief_scale: 1.0
  pole_type_shares:
  - 0.25
  - 0.4
  - 0.27
  - 0.08
  pole_attachment_prob: 0.35
  n_lasers: 32
  azimuth_step_deg: 0.122
  max_range_m: 100.0
  min_range_m: 2.0
  range_noise_m: 0.02
  dropout_prob: 0.05
  signal_threshold: 0.08
  rear_blind_center_deg: 183.0
  rear_blind_width_deg: 20.0
  rear_fixture: true
  intensity_gain: 2.2
  intensity_incidence_weight: 0.4
  intensity_noise: 12.0
  start_hour_utc: 14
