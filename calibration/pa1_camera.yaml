# drogue camera calibration, written by: drogue calib fit-curve calibration/pa1_lens_curve.csv --base calibration/pa1_camera.yaml --out calibration/pa1_camera.yaml
format: drogue.camera/1
name: PA-1 on-board camera (LOCAM III 16 mm, Angenieux 5.9 mm f/1.8 R7), 1920x1080 digitization
image: {width_px: 1920, height_px: 1080}
intrinsics: {fx_px: 841.9, fy_px: 841.9, cx_px: 830.0, cy_px: 540.0, lens_focal_length_mm: 5.9}
distortion:
  model: plumb_bob
  k1: -0.026435699899737528
  k2: 0.00808516020599933
  p1: 0.0
  p2: 0.0
  k3: -0.0010807373194412903
  source: k1, k2, k3 fitted to the radial curve pa1_lens_curve.csv by `drogue calib fit-curve`; p1 = p2
    = 0
  fit: {curve: pa1_lens_curve.csv, curve_sha256: 4218b40b115d4581cfd0c10bab575a00e269921827fee44c32fcc823b3249eb3,
    points: 31, rms_residual_px: 0.1462, max_residual_px: 0.3349}
mounting:
  R_body_from_camera:
  - [0.0, 0.0, 1.0]
  - [0.0, -1.0, 0.0]
  - [1.0, 0.0, 0.0]
  camera_position_body_m: [1.7, 0.4, 1.25]
  source: 'representative estimate: the PA-1 camera pose is not public. The optical axis looks along +x_B
    toward the drogues, the image''s horizontal axis (camera x) lies in the pitch plane (+z_B) and the
    vertical (camera y, down) in the yaw plane (-y_B), as docs/conventions.md derives from the paper''s pitch and
    yaw ranges. The position: on the forward bay''s surface, 0.3 m aft of and 0.5 m further off the axis
    than the drogue attach points (pa1_vehicle.yaml), to one side.'
timing:
  frame_rate_fps: 200.0
  source: the PA-1 analysis's published camera rate (the LOCAM III ran at 200 frames/s); film time is
    frame index / 200 s, whatever rate the digitized movie plays at
notes: fx, fy, cx, cy, the lens and the frame size are the PA-1 analysis's published values; the distortion
  is fitted to a representative lens curve (pa1_lens_curve.csv), since the maker's curve is not public;
  the mounting is an estimate.
