# The Scenario of the robot sorting cell on the `lab` waste world (drake_systems/scenario.py): the UR5 on a
# 10 cm pedestal at the origin, the work bin 0.5 m ahead (from presets/lab.yaml), the place bin beside it,
# a 320x240 RGB-D camera above; the ground truth as its eyes and the paper's erosion grasp rule.
cell:
  domain: lab
  width: 320
  height: 240
  n_paper: null
  contaminant_on_top: true  # the trial contaminant drops after the paper, onto it (false: among it)
  robot_base: [0.0, 0.0, 0.10, 0.0]
  pedestal_size: [0.16, 0.16]
  place_bin:
    center: [0.25, -0.46]
    inner_size: [0.50, 0.40]
    wall_height: 0.10
    wall_thickness: 0.012
    color: [0.15, 0.35, 0.75, 1.0]
  camera:
    # kinect_v2: a Kinect-v2-like depth sensor (512x424, 70.6 x 60 deg, noise, holes, flying pixels, 1 mm steps,
    # 0.5-4.5 m) registered to the colour image (drake_systems/depth_model.py); ideal: exact pinhole depth
    depth_model: kinect_v2
    kinect_v2:
      width: 512
      height: 424
      fov_x_deg: 70.6
      fov_y_deg: 60.0
      offset_m: [0.0, 0.0, 0.0]
      min_range_m: 0.5
      max_range_m: 4.5
      noise_mm: [1.5, -0.5, 0.3]
      quantization_m: 0.001
      edge_jump_m: 0.02
      edge_hole_probability: 0.5
      flying_pixel_probability: 0.3
      specular_min_ks: 0.55
      specular_dropout: 0.35
      dark_max_albedo: 0.1
      dark_dropout: 0.5
      hole_blob_px: 2.0
      seed: 0
  suction:
    radius: 0.015
    pressure: 60000.0
    max_gap: 0.006
    seal_tolerance: 0.003
    lip_points: 12
    seal_threshold: 0.5
  planner:
    joint_speed: 2.2
    descend_speed: 0.05
    lift_height: 0.20
  max_trial_time: 14.0
  settle_max_time: 1.5
  settle_v_tol: 0.01
  settle_w_tol: 0.2
segmenter:
  kind: oracle  # or: {kind: checkpoint, options: {path: models/segmenters/no_aug.pt}}
  options: {}
grasp:
  choice: erosion  # or seal, or a chooser registered with wastegan.grasp.register_grasp_chooser
  approach_offset_m: 0.08
  descend_offset_m: 0.012
