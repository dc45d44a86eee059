# Defaults of dac_node (and of dac_match / dac_bag, which read the same file).
# Generated from dac_ros/config.py: python -m dac_ros.config > config/dac.yaml
# Use: ros2 run dac_ros dac_node --ros-args --params-file config/dac.yaml
#  or: dac_node --ros-args --params-file config/dac.yaml -p susan.max_features:=300
# Read-only settings (attributes.names, image_transport) can only be set at start-up.
/**:
  ros__parameters:
    # Input transport, as image_transport names it: raw (sensor_msgs/Image on image) or compressed (sensor_msgs/CompressedImage on <image>/compressed)
    image_transport: "raw"
    # Processing rate cap, Hz (0 = unlimited); frames beyond are dropped
    max_rate: 0.0
    # Frames that may wait for the matcher, in arrival order: 1 keeps only the newest (a frame arriving while one waits replaces it, counted dropped); more absorb a slow frame at the cost of latency (a frame arriving when all wait drops the oldest; with max_rate the newest is taken, the others dropped)
    queue_depth: 1
    # Longest a frame may take, decoding to matching, s (0 = no limit): DAC stops there and the pair is published as not converged; a frame still in an earlier stage then is skipped
    time_budget: 1.0
    # Warn when no image arrived for this long, s (0 = never)
    no_image_warning: 5.0
    # Period of the statistics log line, s (0 = never, else at least 1)
    stats_period: 10.0
    # Period of the node's status on /diagnostics (diagnostic_msgs/DiagnosticArray), s (0 = none, else at least 0.1); the level is judged on the last 5 s
    diagnostics_period: 1.0
    live_view:
      # Serve a Foxglove WebSocket with the input image, the matches, occlusions and track trails as annotations, and the statistics (needs pip install "dac_ros[foxglove]")
      enabled: false
      # Address the live view listens on (0.0.0.0: every interface). It has no authentication and no TLS: anyone who can reach the address sees the camera, so keep it on loopback and tunnel to it (ssh -L 8765:127.0.0.1:8765); the node warns when it listens beyond loopback
      host: "127.0.0.1"
      # Live view clients served at once; more are refused (counted in /diagnostics). Each holds at most 16 messages and 1 MB in the view (about 2.5 MB at VGA)
      max_clients: 4
      # Port of the live view (Foxglove's default 8765; 0 = any free port, logged)
      port: 8765
      # Positions of each track drawn as its trail in the live view
      trail_length: 10
    imu:
      # Subscribe to imu (sensor_msgs/Imu) and predict each pair's rotation from the gyro (needs camera_info; without it the IMU is not used, with a warning)
      enabled: false
      # Added to the IMU's stamps to give camera time, s (t_camera = t_imu + offset)
      time_offset: 0.0
      # Longest gap between two IMU samples integrated across, s; a longer one leaves the pair without the gyro
      max_gap: 0.05
    imu.camera_from_imu:
      # Rotation from the IMU's axes to the camera's optical axes (x right, y down, z forward), a unit quaternion (x, y, z, w); identity: the IMU reports in the camera's optical frame
      x: 0.0
      # See imu.camera_from_imu.x
      y: 0.0
      # See imu.camera_from_imu.x
      z: 0.0
      # See imu.camera_from_imu.x
      w: 1.0
    # Worker processes of the frame pipeline: 1 decodes, detects and matches each frame in turn; 2 detects the next frame in a second process while the pair before is matched (the same results; slower on this 2-vCPU benchmark machine, where the two slow each other down: see docs/node.md); 0 = the cores available, at most 2
    threads: 1
    # Which points DAC matches: susan (SUSAN's corners, the paper's) or good_features (OpenCV's goodFeaturesToTrack, quality 0.01, 7 px apart); SUSAN's settings give both the count (max_features), the smoothing and the USAN attributes
    detector: "susan"
    susan:
      # SUSAN brightness difference threshold t, grey levels (used when auto_threshold is 0)
      brightness_threshold: 20.0
      # SUSAN geometric threshold g in 1/100 mask pixels; 0 = reference default (1850 corners, 2650 edges)
      geometric_threshold: 0.0
      # Feature kind: full (corners with false-positive tests), quick (corners, no tests), edges (edgels)
      mode: "full"
      # Corner non-maximum suppression window (5 or 7)
      nms_size: 5
      # Strongest features kept per frame
      max_features: 1000
      # Minimum spacing between kept features, px (0 = off)
      min_distance: 0.0
      # Gaussian sigma applied before SUSAN, px (0 = the reference program)
      presmooth: 2.0
      # If > 0, t = this factor times the frame's contrast (mean absolute difference of adjacent pixels after presmooth), clipped to 2..60 and smoothed over frames; brightness_threshold is then unused (0 = fixed t)
      auto_threshold: 2.75
      # With auto_threshold: detect again with t lowered by fill_factor while fewer than max_features corners are found, at most this many times (0 = the contrast rule alone)
      fill_steps: 4
      # Factor of each lowering of the automatic t (fill_steps)
      fill_factor: 0.85
      # Refine corner positions to sub-pixel by a parabola fit of the SUSAN response
      subpixel: true
    attributes:
      # Attribute columns, from: intensity, edgeness, cornerness_pos, cornerness_neg, usan_area, usan_cx, usan_cy, moravec, laplacian3, laplacian5, i_nn, i_tt, x, y, patch (the paper's list is all but patch)
      names: ["x", "y", "patch"]
      # Weight of the x, y columns (in units of coordinate_scale)
      coordinate_weight: 1.25
      # Pixels per unit of the x, y columns
      coordinate_scale: 50.0
      # Gaussian smoothing before derivatives, px
      sigma: 1.0
      # Half size of the patch attribute family, px
      patch_radius: 6
      # Sampling step of the patch attribute family, px
      patch_step: 3
    dac:
      # Learning rate alpha at t = 1
      alpha_initial: 0.1
      # Learning-rate floor
      alpha_final: 0.01
      # Gaussian neighbourhood radius rho at t = 1, px
      rho_initial: 150.0
      # Neighbourhood radius floor, px
      rho_final: 10.0
      # Winner acceptance radius delta at t = 1, attribute units; 0 = the paper's heuristic (constant)
      delta_initial: 1.0
      # Acceptance radius floor; 0 = same as delta_initial
      delta_final: 0.25
      # k of the delta heuristic k * (mean(D) - std(D))
      delta_factor: 1.15
      # Columns the neighbourhood update moves: coordinates (x, y only; the winner learns all) or all
      neighbours_move: "coordinates"
      # Epoch limit; reached without agreement means not converged
      max_epochs: 10
      # Stop once delta is at its floor and an epoch changed no state (not in the paper)
      stop_when_stalled: true
    # Seed of DAC's presentation order (runs repeat exactly)
    seed: 0
    refine:
      # Drop matches that disagree with a RANSAC homography or fundamental matrix
      model: "none"
      # RANSAC inlier threshold, px
      threshold: 3.0
      # Drop a match whose displacement lies more than this many px from the affine motion of its nearest other matches (on the surface most of them are on, or the one beside it); 0: off
      coherence_px: 4.0
      # Drop a match whose opposite half neighbourhoods (left and right, or top and bottom) correlate with the other frame's by more than this apart (twice this for a match of two detections, which are put to a pixel, not placed by the track rescue): the neighbourhood straddles two surfaces that moved apart, a corner a nearer surface's outline makes with the texture behind it; 0: off
      edge_asymmetry: 0.3
    occlusion:
      # A feature DAC left unmatched is UNCONFIRMED (visible) when its neighbourhood correlates at least this well where its matched neighbours' motion carries it, or, where the correlation is blind (beyond a frame, at a depth edge, a texture too fine), the way back ends where it started; else OCCLUDED (hidden), or OUT_OF_VIEW
      visible_ncc: 0.7
    prior:
      # Predict each pair's motion before DAC: stream (the previous pair's motion; a coarse pass when there is none or it fails), coarse (a coarse pass for every pair), cold (every pair a cold start, as in the paper)
      mode: "stream"
      # The coarse pass matches the frames downscaled by 2^level
      coarse_level: 1
      # Features per frame in the coarse pass
      coarse_features: 300
      # Matches that must agree with one homography for a prior to be kept
      min_support: 20
      # ... and the share of the pair's matches they must be ...
      min_inlier_ratio: 0.5
      # ... and the share of the previous pair's (else the next prior is tried: the motion those matches agree on, the coarse pass, a cold start)
      min_support_kept: 0.5
      # Inlier distance of those homography fits, px
      fit_threshold: 3.0
      # With a prior, rho starts at this many times its uncertainty (px)
      rho_per_px: 5.0
      # With a prior, rho's floor, px (at least dac.rho_final)
      rho_final: 25.0
      # With a prior, delta starts at hypot(this, the coordinates' cost of twice the uncertainty), attribute units
      delta_photometric: 0.45
      # With a prior, DAC ends after this many epochs with delta at its floor (at least 2 epochs; 0 = only by its stop criteria)
      epochs_at_floor: 1
      # With the aligned prior (frame 2's features found again by the alignment), delta starts at hypot(this, the coordinates' cost of twice the uncertainty), attribute units
      aligned_delta_photometric: 0.3
      # With the aligned prior, DAC's epoch limit (0 = as the other priors: prior.epochs_at_floor)
      aligned_epochs: 1
      # With an IMU: how far the gyro's prediction is taken to be off before its errors are measured (the rotation is known, a translation is not), px
      gyro_uncertainty: 10.0
      # With the aligned prior: where the alignment's placements show parallax (depth, a moving camera: their offsets from one homography vary smoothly), predict each feature by the offset of the placements near it
      parallax: true
      # With prior.mode cold, DAC's delta ends here, attribute units (0 = dac.delta_final, the floor with a prior)
      cold_delta_final: 0.6
    pipeline:
      # Reset the matcher when consecutive stamps are further apart than this, s (0 = auto: 10 median frame intervals, at least 1 s)
      max_time_gap: 0.0
      # Keep tracks alive: each feature of the previous frame is looked for in this one by aligning its neighbourhood (pyramidal Lucas-Kanade from where it is expected, forward-backward check: the rescue.* settings) and placed where it is found, replacing a detection within 2 px; DAC matches these features like any other
      rescue_alignment: true
    rescue:
      # Alignment window side where a motion is predicted (stream, gyro), px
      window: 9
      # Alignment window side from the next prediction or a motion found, px
      retry_window: 13
      # Pyramid levels of those alignments
      levels: 3
      # Alignment window side where no motion is predicted (a first pair), px
      search_window: 21
      # Pyramid levels of that search
      search_levels: 3
      # The wide search runs while more than this share of the features is still unfound
      search_share: 0.5
      # Features the wide search tries first: if they fit no homography, the coarse pass gives the motion instead; if they fit one, the rest start where it puts them
      search_probe: 200
      # The rest start at full resolution where that motion moves a window's corners less than this from a shift, px; elsewhere in the frame warped back by it
      shift_corner_px: 1.5
      # Features still unfound are aligned again from the motion the others found, unless that start is within this of one tried, px
      retry_same_px: 1.0
      # Forward-backward check: the way back must land within this of the origin, px
      round_trip_px: 0.3
      # Pyramid levels of the way back (it starts at the origin)
      check_levels: 0
      # A detection this close to a placed feature is the same corner (dropped), px
      spacing_px: 2.0
    parallax:
      # A placement is off the alignment's homography beyond this residual, px
      off_model_px: 4.0
      # Coherent: its residual within this of its neighbours' median; a match agrees with the local motion within this, px
      agree_px: 1.5
      # A match the median misses agrees within this of its neighbours' affine motion, px
      affine_agree_px: 0.7
      # An off-model placement is ambiguous (repeated structure) when frame 2 correlates this well there and where the homography puts it (NCC)
      ambiguous_ncc: 0.5
      # The correction needs at least this many coherent placements off the homography
      min_coherent: 50
      # ... and this share of all placements
      min_share: 0.15
    image:
      # Significant bits of 16-bit images, 8 to 16 (0 = from each frame's maximum)
      bit_depth: 0
      # Largest image accepted, width x height pixels (checked before decoding; default DCI 4K)
      max_pixels: 8847360
