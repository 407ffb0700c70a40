# The robot cell: a light plastic bin on the table in front of a UR5 (robot base at the world origin,
# bin centred 0.5 m ahead along +x), a lower camera, brighter and cooler lighting, sparser clutter.
# Its objects are the plant's (the sorting_line set: the same paper and contaminant families), so
# what changes from plant to lab is the scene: bin instead of belt, light, camera, clutter density,
# and a static RGB-D camera's image effects (noise and compression, no belt motion blur).
# The first robot-cell world is `lab_v1`. As in the paper's robot protocol, paper waste is the background
# of the workspace: a layer of flat sheets covers about 80 % of the bin floor before the clutter (and a
# trial's contaminant) drops onto it; `lab_sparse` is the same world without the layer.
name: lab
surface:
  kind: bin
  height: 0.0
  center: [0.5, 0.0]
  size: [1.0, 0.8]
  brightness: [170.0, 225.0]
  tint: [0.92, 1.06]
  texture_pool: 8
  wall_height: 0.08
  wall_thickness: 0.015
  wear: [0.2, 0.5]
work_area:
  center: [0.5, 0.0]
  size: [0.62, 0.46]
  inner_fraction: 0.6
camera:
  height: 0.8
  fov_y_deg: 42.0
  offset: [0.0, 0.0]
  position_jitter: 0.015
  angle_jitter_deg: 1.5
  near: 0.05
  far: 3.0
lighting:
  n_lights: [1, 3]
  intensity: [0.45, 0.8]
  elevation_deg: [45.0, 85.0]
  warmth: [-0.15, 0.02]
  camera_light: [0.25, 0.45]
  shadows: true
objects:
  n_paper: [5, 8]
  n_contaminants: [1, 3]
  contaminant_weights: [0.3, 0.25, 0.2, 0.25]
  mesh_pool: 64
  max_tilt_deg: 0.5
  drop_gap: 0.001
  candidates: 8
  object_set: sorting_line
  paper_layer:
    cover: 0.8
    max_sheets: 30
    candidates: 16
    max_height: 0.03
settle:
  time_step: 0.002
  max_time: 0.6  # the layer and the clutter come to rest (about 0.6 s of simulated time)
  check_interval: 0.02
  v_tol: 0.05
  w_tol: 1.0
postprocess:
  motion_blur_px: [0.0, 0.0]
  motion_blur_angle_deg: [0.0, 0.0]
  noise_sigma: [1.5, 3.0]
  jpeg_quality: [75, 90]
  vignetting: [0.05, 0.15]
