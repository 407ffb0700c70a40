cup_radius_m: 0.015
score_type: softmax
threshold: 0.5
min_area_px: 50
top_k: 1
classes:
- 1
- 2
- 3
- 4
normal_window: 15
method: fast
thinning_kernel: square
nominal_depth_m: 1.0
fallback_radius_px: 8.0
approach_offset_m: 0.08
descend_offset_m: 0.012
