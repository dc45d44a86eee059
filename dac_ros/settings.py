"""Every setting of dac_ros, one row each: the node's parameters, the YAML file and the tools'
parameter-file reading all come from :data:`SETTINGS` (:mod:`dac_ros.config` builds the
configs from them).

Each :class:`Setting` has a flat dotted name (``susan.brightness_threshold``), a default, a
description, a range or choices, whether it can change while running, and a scope:
``pipeline`` settings build the frozen configs of the core (:func:`~dac_ros.config.
pipeline_config`), ``node`` settings belong to ``dac_node`` alone (``dac_match``/``dac_bag``
accept and ignore them in a parameter file). Defaults and choice lists come from the modules
that own them (:class:`~dac_ros.susan.SusanConfig`, :class:`~dac_ros.attributes.
AttributeConfig`, :class:`~dac_ros.dac.DacConfig`, :class:`~dac_ros.image_codec.
DecodeConfig`, :class:`~dac_ros.prior.PriorConfig`), so the library and the node behave the
same "by default".
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from . import prior, refine, susan, visibility
from .attributes import ATTRIBUTE_NAMES, AttributeConfig
from .dac import DacConfig
from .detector import DETECTORS
from .image_codec import DecodeConfig
from .prior import PriorConfig
from .tuning import ParallaxConfig, RescueConfig

__all__ = [
    "NODE_SETTINGS",
    "PIPELINE_SETTINGS",
    "ROS_PARAMETER_NAMES",
    "SETTINGS",
    "SETTINGS_BY_NAME",
    "Setting",
]


@dataclass(frozen=True)
class Setting:
    """One setting: ``name`` (dotted), ``default``, ``description`` (with units), the range
    ``low``..``high`` or ``choices``, ``read_only`` (start-up only), ``scope`` ("pipeline"
    or "node") and ``off_or_at_least``: a number setting that is either 0 (off) or at least
    this.
    """

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    choices: tuple[str, ...] | None = None
    read_only: bool = False
    scope: str = "pipeline"
    off_or_at_least: float | None = None


_SUSAN, _ATTRIBUTES, _DAC, _DECODE, _PRIOR = (
    susan.SusanConfig(),
    AttributeConfig(),
    DacConfig(),
    DecodeConfig(),
    PriorConfig(),
)
_RESCUE, _PARALLAX = RescueConfig(), ParallaxConfig()
_DAC_DELTA = _DAC.delta or (0.0, 0.0)  # the pipeline's default is a schedule, never None

SETTINGS: tuple[Setting, ...] = (
    # dac_node
    Setting(
        "image_transport",
        "raw",
        "Input transport, as image_transport names it: raw (sensor_msgs/Image on image) or "
        "compressed (sensor_msgs/CompressedImage on <image>/compressed)",
        choices=("raw", "compressed"),
        read_only=True,
        scope="node",
    ),
    Setting(
        "max_rate",
        0.0,
        "Processing rate cap, Hz (0 = unlimited); frames beyond are dropped",
        0.0,
        1000.0,
        scope="node",
    ),
    Setting(
        "queue_depth",
        1,
        "Frames that may wait for the matcher, in arrival order: 1 keeps only the newest (a "
        "frame arriving while one waits replaces it, counted dropped); more absorb a slow "
        "frame at the cost of latency (a frame arriving when all wait drops the oldest; with "
        "max_rate the newest is taken, the others dropped)",
        1,
        16,
        read_only=True,
        scope="node",
    ),
    Setting(
        "time_budget",
        1.0,
        "Longest a frame may take, decoding to matching, s (0 = no limit): DAC stops there "
        "and the pair is published as not converged; a frame still in an earlier stage "
        "then is skipped",
        0.0,
        3600.0,
        scope="node",
    ),
    Setting(
        "no_image_warning",
        5.0,
        "Warn when no image arrived for this long, s (0 = never)",
        0.0,
        3600.0,
        scope="node",
    ),
    Setting(
        "stats_period",
        10.0,
        "Period of the statistics log line, s (0 = never, else at least 1)",
        0.0,
        3600.0,
        scope="node",
        off_or_at_least=1.0,
    ),
    Setting(
        "diagnostics_period",
        1.0,
        "Period of the node's status on /diagnostics (diagnostic_msgs/DiagnosticArray), s "
        "(0 = none, else at least 0.1); the level is judged on the last 5 s",
        0.0,
        3600.0,
        scope="node",
        off_or_at_least=0.1,
    ),
    Setting(
        "live_view.enabled",
        False,
        "Serve a Foxglove WebSocket with the input image, the matches, occlusions and track "
        'trails as annotations, and the statistics (needs pip install "dac_ros[foxglove]")',
        read_only=True,
        scope="node",
    ),
    Setting(
        "live_view.host",
        "127.0.0.1",
        "Address the live view listens on (0.0.0.0: every interface). It has no "
        "authentication and no TLS: anyone who can reach the address sees the camera, so "
        "keep it on loopback and tunnel to it (ssh -L 8765:127.0.0.1:8765); the node warns "
        "when it listens beyond loopback",
        read_only=True,
        scope="node",
    ),
    Setting(
        "live_view.max_clients",
        4,
        "Live view clients served at once; more are refused (counted in /diagnostics). "
        "Each holds at most 16 messages and 1 MB in the view (about 2.5 MB at VGA)",
        1,
        64,
        read_only=True,
        scope="node",
    ),
    Setting(
        "live_view.port",
        8765,
        "Port of the live view (Foxglove's default 8765; 0 = any free port, logged)",
        0,
        65535,
        read_only=True,
        scope="node",
    ),
    Setting(
        "live_view.trail_length",
        10,
        "Positions of each track drawn as its trail in the live view",
        2,
        1000,
        read_only=True,
        scope="node",
    ),
    Setting(
        "imu.enabled",
        False,
        "Subscribe to imu (sensor_msgs/Imu) and predict each pair's rotation from the gyro "
        "(needs camera_info; without it the IMU is not used, with a warning)",
        read_only=True,
        scope="node",
    ),
    Setting(
        "imu.time_offset",
        0.0,
        "Added to the IMU's stamps to give camera time, s (t_camera = t_imu + offset)",
        -1.0,
        1.0,
        scope="node",
    ),
    Setting(
        "imu.max_gap",
        0.05,
        "Longest gap between two IMU samples integrated across, s; a longer one leaves "
        "the pair without the gyro",
        0.001,
        10.0,
        scope="node",
    ),
    Setting(
        "imu.camera_from_imu.x",
        0.0,
        "Rotation from the IMU's axes to the camera's optical axes (x right, y down, z "
        "forward), a unit quaternion (x, y, z, w); identity: the IMU reports in the "
        "camera's optical frame",
        -1.0,
        1.0,
        read_only=True,
        scope="node",
    ),
    Setting(
        "imu.camera_from_imu.y",
        0.0,
        "See imu.camera_from_imu.x",
        -1.0,
        1.0,
        read_only=True,
        scope="node",
    ),
    Setting(
        "imu.camera_from_imu.z",
        0.0,
        "See imu.camera_from_imu.x",
        -1.0,
        1.0,
        read_only=True,
        scope="node",
    ),
    Setting(
        "imu.camera_from_imu.w",
        1.0,
        "See imu.camera_from_imu.x",
        -1.0,
        1.0,
        read_only=True,
        scope="node",
    ),
    Setting(
        "threads",
        1,
        "Worker processes of the frame pipeline: 1 decodes, detects and matches each frame "
        "in turn; 2 detects the next frame in a second process while the pair before is "
        "matched (the same results; slower on this 2-vCPU benchmark machine, where the "
        "two slow each other down: see docs/node.md); 0 = the cores available, at most 2",
        0,
        256,
        read_only=True,
        scope="node",
    ),
    Setting(
        "detector",
        "susan",
        "Which points DAC matches: susan (SUSAN's corners, the paper's) or good_features "
        "(OpenCV's goodFeaturesToTrack, quality 0.01, 7 px apart); SUSAN's settings give both "
        "the count (max_features), the smoothing and the USAN attributes",
        choices=tuple(DETECTORS),
    ),
    # SUSAN (Smith & Brady 1997)
    Setting(
        "susan.brightness_threshold",
        _SUSAN.t,
        "SUSAN brightness difference threshold t, grey levels (used when auto_threshold is 0)",
        1.0,
        255.0,
    ),
    Setting(
        "susan.geometric_threshold",
        0.0,
        "SUSAN geometric threshold g in 1/100 mask pixels; 0 = reference default (1850 "
        "corners, 2650 edges)",
        0.0,
        3700.0,
    ),
    Setting(
        "susan.mode",
        _SUSAN.mode,
        "Feature kind: full (corners with false-positive tests), quick (corners, no tests), "
        "edges (edgels)",
        choices=susan.MODES,
    ),
    Setting("susan.nms_size", _SUSAN.nms, "Corner non-maximum suppression window (5 or 7)", 5, 7),
    Setting(
        "susan.max_features", _SUSAN.max_features, "Strongest features kept per frame", 1, 20000
    ),
    Setting(
        "susan.min_distance",
        _SUSAN.min_distance,
        "Minimum spacing between kept features, px (0 = off)",
        0.0,
        100.0,
    ),
    Setting(
        "susan.presmooth",
        _SUSAN.presmooth,
        "Gaussian sigma applied before SUSAN, px (0 = the reference program)",
        0.0,
        5.0,
    ),
    Setting(
        "susan.auto_threshold",
        _SUSAN.auto_threshold,
        "If > 0, t = this factor times the frame's contrast (mean absolute difference of "
        "adjacent pixels after presmooth), clipped to 2..60 and smoothed over frames; "
        "brightness_threshold is then unused (0 = fixed t)",
        0.0,
        100.0,
    ),
    Setting(
        "susan.fill_steps",
        _SUSAN.fill_steps,
        "With auto_threshold: detect again with t lowered by fill_factor while fewer than "
        "max_features corners are found, at most this many times (0 = the contrast rule "
        "alone)",
        0,
        20,
    ),
    Setting(
        "susan.fill_factor",
        _SUSAN.fill_factor,
        "Factor of each lowering of the automatic t (fill_steps)",
        0.05,
        0.99,
    ),
    Setting(
        "susan.subpixel",
        _SUSAN.subpixel,
        "Refine corner positions to sub-pixel by a parabola fit of the SUSAN response",
    ),
    # Attributes (DAC paper sec. 2)
    Setting(
        "attributes.names",
        list(_ATTRIBUTES.names),
        "Attribute columns, from: "
        + ", ".join(ATTRIBUTE_NAMES)
        + " (the paper's list is all but patch)",
        read_only=True,
    ),
    Setting(
        "attributes.coordinate_weight",
        _ATTRIBUTES.coordinate_weight,
        "Weight of the x, y columns (in units of coordinate_scale)",
        0.0,
        100.0,
    ),
    Setting(
        "attributes.coordinate_scale",
        _ATTRIBUTES.coordinate_scale,
        "Pixels per unit of the x, y columns",
        1.0,
        10000.0,
    ),
    Setting(
        "attributes.sigma", _ATTRIBUTES.sigma, "Gaussian smoothing before derivatives, px", 0.0, 5.0
    ),
    Setting(
        "attributes.patch_radius",
        _ATTRIBUTES.patch_radius,
        "Half size of the patch attribute family, px",
        1,
        32,
    ),
    Setting(
        "attributes.patch_step",
        _ATTRIBUTES.patch_step,
        "Sampling step of the patch attribute family, px",
        1,
        32,
    ),
    # DAC (Cirrincione & Cirrincione 2007); the paper's readings stay in DacConfig
    Setting("dac.alpha_initial", _DAC.alpha[0], "Learning rate alpha at t = 1", 1e-4, 1.0),
    Setting("dac.alpha_final", _DAC.alpha[1], "Learning-rate floor", 1e-4, 1.0),
    Setting(
        "dac.rho_initial",
        _DAC.rho[0],
        "Gaussian neighbourhood radius rho at t = 1, px",
        0.1,
        10000.0,
    ),
    Setting("dac.rho_final", _DAC.rho[1], "Neighbourhood radius floor, px", 0.1, 10000.0),
    Setting(
        "dac.delta_initial",
        _DAC_DELTA[0],
        "Winner acceptance radius delta at t = 1, attribute units; 0 = the paper's heuristic "
        "(constant)",
        0.0,
        1e6,
    ),
    Setting(
        "dac.delta_final",
        _DAC_DELTA[1],
        "Acceptance radius floor; 0 = same as delta_initial",
        0.0,
        1e6,
    ),
    Setting(
        "dac.delta_factor",
        _DAC.delta_factor,
        "k of the delta heuristic k * (mean(D) - std(D))",
        0.1,
        10.0,
    ),
    Setting(
        "dac.neighbours_move",
        "coordinates",
        "Columns the neighbourhood update moves: coordinates (x, y only; the winner learns "
        "all) or all",
        choices=("coordinates", "all"),
    ),
    Setting(
        "dac.max_epochs",
        _DAC.max_epochs,
        "Epoch limit; reached without agreement means not converged",
        1,
        1000,
    ),
    Setting(
        "dac.stop_when_stalled",
        _DAC.stop_when_stalled,
        "Stop once delta is at its floor and an epoch changed no state (not in the paper)",
    ),
    Setting(
        "seed", _DAC.seed, "Seed of DAC's presentation order (runs repeat exactly)", 0, 2**31 - 1
    ),
    # Optional refinement (off by default: the raw DAC matches are the primary result)
    Setting(
        "refine.model",
        "none",
        "Drop matches that disagree with a RANSAC homography or fundamental matrix",
        choices=refine.MODELS,
    ),
    Setting("refine.threshold", 3.0, "RANSAC inlier threshold, px", 0.1, 100.0),
    # Each match against its neighbours' motion (dac_ros.coherence): no global model
    Setting(
        "refine.coherence_px",
        4.0,
        "Drop a match whose displacement lies more than this many px from the affine motion "
        "of its nearest other matches (on the surface most of them are on, or the one beside "
        "it); 0: off",
        0.0,
        100.0,
    ),
    # Each match's neighbourhood, half by half (dac_ros.patches.half_asymmetry)
    Setting(
        "refine.edge_asymmetry",
        0.3,
        "Drop a match whose opposite half neighbourhoods (left and right, or top and bottom) "
        "correlate with the other frame's by more than this apart (twice this for a match of "
        "two detections, which are put to a pixel, not placed by the track rescue): the "
        "neighbourhood straddles two surfaces that moved apart, a corner a nearer surface's "
        "outline makes with the texture behind it; 0: off",
        0.0,
        2.0,
    ),
    # The published occlusion maps (dac_ros.visibility)
    Setting(
        "occlusion.visible_ncc",
        visibility.VISIBLE_NCC,
        "A feature DAC left unmatched is UNCONFIRMED (visible) when its neighbourhood "
        "correlates at least this well where its matched neighbours' motion carries it, or, "
        "where the correlation is blind (beyond a frame, at a depth edge, a texture too fine), "
        "the way back ends where it started; else OCCLUDED (hidden), or OUT_OF_VIEW",
        -1.0,
        1.0,
    ),
    # Motion prior (beyond the paper: dac_ros.prior)
    Setting(
        "prior.mode",
        _PRIOR.mode,
        "Predict each pair's motion before DAC: stream (the previous pair's motion; a coarse "
        "pass when there is none or it fails), coarse (a coarse pass for every pair), cold "
        "(every pair a cold start, as in the paper)",
        choices=prior.MODES,
    ),
    Setting(
        "prior.coarse_level",
        _PRIOR.coarse_level,
        "The coarse pass matches the frames downscaled by 2^level",
        0,
        4,
    ),
    Setting(
        "prior.coarse_features",
        _PRIOR.coarse_features,
        "Features per frame in the coarse pass",
        8,
        20000,
    ),
    Setting(
        "prior.min_support",
        _PRIOR.min_support,
        "Matches that must agree with one homography for a prior to be kept",
        4,
        100000,
    ),
    Setting(
        "prior.min_inlier_ratio",
        _PRIOR.min_inlier_ratio,
        "... and the share of the pair's matches they must be ...",
        0.0,
        1.0,
    ),
    Setting(
        "prior.min_support_kept",
        _PRIOR.min_support_kept,
        "... and the share of the previous pair's (else the next prior is tried: the "
        "motion those matches agree on, the coarse pass, a cold start)",
        0.0,
        1.0,
    ),
    Setting(
        "prior.fit_threshold",
        _PRIOR.fit_threshold,
        "Inlier distance of those homography fits, px",
        0.1,
        100.0,
    ),
    Setting(
        "prior.rho_per_px",
        _PRIOR.rho_per_px,
        "With a prior, rho starts at this many times its uncertainty (px)",
        0.1,
        100.0,
    ),
    Setting(
        "prior.rho_final",
        _PRIOR.rho_final,
        "With a prior, rho's floor, px (at least dac.rho_final)",
        0.1,
        10000.0,
    ),
    Setting(
        "prior.delta_photometric",
        _PRIOR.delta_photometric,
        "With a prior, delta starts at hypot(this, the coordinates' cost of twice the "
        "uncertainty), attribute units",
        0.01,
        100.0,
    ),
    Setting(
        "prior.epochs_at_floor",
        _PRIOR.epochs_at_floor,
        "With a prior, DAC ends after this many epochs with delta at its floor (at least 2 "
        "epochs; 0 = only by its stop criteria)",
        0,
        1000,
    ),
    Setting(
        "prior.aligned_delta_photometric",
        _PRIOR.aligned_delta_photometric,
        "With the aligned prior (frame 2's features found again by the alignment), delta "
        "starts at hypot(this, the coordinates' cost of twice the uncertainty), attribute units",
        0.01,
        100.0,
    ),
    Setting(
        "prior.aligned_epochs",
        _PRIOR.aligned_epochs,
        "With the aligned prior, DAC's epoch limit (0 = as the other priors: "
        "prior.epochs_at_floor)",
        0,
        1000,
    ),
    Setting(
        "prior.gyro_uncertainty",
        _PRIOR.gyro_uncertainty,
        "With an IMU: how far the gyro's prediction is taken to be off before its errors "
        "are measured (the rotation is known, a translation is not), px",
        0.5,
        1000.0,
    ),
    Setting(
        "prior.parallax",
        _PRIOR.parallax,
        "With the aligned prior: where the alignment's placements show parallax (depth, a "
        "moving camera: their offsets from one homography vary smoothly), predict each "
        "feature by the offset of the placements near it",
    ),
    Setting(
        "prior.cold_delta_final",
        _PRIOR.cold_delta_final,
        "With prior.mode cold, DAC's delta ends here, attribute units (0 = dac.delta_final, "
        "the floor with a prior)",
        0.0,
        1e6,
    ),
    # Frame handling
    Setting(
        "pipeline.max_time_gap",
        0.0,
        "Reset the matcher when consecutive stamps are further apart than this, s (0 = auto: "
        "10 median frame intervals, at least 1 s)",
        0.0,
        1e9,
    ),
    Setting(
        "pipeline.rescue_alignment",
        True,
        "Keep tracks alive: each feature of the previous frame is looked for in this one by "
        "aligning its neighbourhood (pyramidal Lucas-Kanade from where it is expected, "
        "forward-backward check: the rescue.* settings) and placed where it is found, "
        "replacing a detection within 2 px; DAC matches these features like any other",
    ),
    # The track rescue's alignment and the parallax check: tuned numbers (docs/design.md)
    Setting(
        "rescue.window",
        _RESCUE.window,
        "Alignment window side where a motion is predicted (stream, gyro), px",
        3,
        101,
    ),
    Setting(
        "rescue.retry_window",
        _RESCUE.retry_window,
        "Alignment window side from the next prediction or a motion found, px",
        3,
        101,
    ),
    Setting("rescue.levels", _RESCUE.levels, "Pyramid levels of those alignments", 0, 8),
    Setting(
        "rescue.search_window",
        _RESCUE.search_window,
        "Alignment window side where no motion is predicted (a first pair), px",
        3,
        101,
    ),
    Setting("rescue.search_levels", _RESCUE.search_levels, "Pyramid levels of that search", 0, 8),
    Setting(
        "rescue.search_share",
        _RESCUE.search_share,
        "The wide search runs while more than this share of the features is still unfound",
        0.0,
        1.0,
    ),
    Setting(
        "rescue.search_probe",
        _RESCUE.search_probe,
        "Features the wide search tries first: if they fit no homography, the coarse pass "
        "gives the motion instead; if they fit one, the rest start where it puts them",
        1,
        100000,
    ),
    Setting(
        "rescue.shift_corner_px",
        _RESCUE.shift_corner_px,
        "The rest start at full resolution where that motion moves a window's corners less "
        "than this from a shift, px; elsewhere in the frame warped back by it",
        0.0,
        100.0,
    ),
    Setting(
        "rescue.retry_same_px",
        _RESCUE.retry_same_px,
        "Features still unfound are aligned again from the motion the others found, unless "
        "that start is within this of one tried, px",
        0.0,
        1e6,
    ),
    Setting(
        "rescue.round_trip_px",
        _RESCUE.round_trip_px,
        "Forward-backward check: the way back must land within this of the origin, px",
        0.0,
        100.0,
    ),
    Setting(
        "rescue.check_levels",
        _RESCUE.check_levels,
        "Pyramid levels of the way back (it starts at the origin)",
        0,
        8,
    ),
    Setting(
        "rescue.spacing_px",
        _RESCUE.spacing_px,
        "A detection this close to a placed feature is the same corner (dropped), px",
        0.0,
        100.0,
    ),
    Setting(
        "parallax.off_model_px",
        _PARALLAX.off_model_px,
        "A placement is off the alignment's homography beyond this residual, px",
        0.0,
        1000.0,
    ),
    Setting(
        "parallax.agree_px",
        _PARALLAX.agree_px,
        "Coherent: its residual within this of its neighbours' median; a match agrees with "
        "the local motion within this, px",
        0.0,
        100.0,
    ),
    Setting(
        "parallax.affine_agree_px",
        _PARALLAX.affine_agree_px,
        "A match the median misses agrees within this of its neighbours' affine motion, px",
        0.0,
        100.0,
    ),
    Setting(
        "parallax.ambiguous_ncc",
        _PARALLAX.ambiguous_ncc,
        "An off-model placement is ambiguous (repeated structure) when frame 2 correlates "
        "this well there and where the homography puts it (NCC)",
        -1.0,
        1.0,
    ),
    Setting(
        "parallax.min_coherent",
        _PARALLAX.min_coherent,
        "The correction needs at least this many coherent placements off the homography",
        0,
        100000,
    ),
    Setting(
        "parallax.min_share",
        _PARALLAX.min_share,
        "... and this share of all placements",
        0.0,
        1.0,
    ),
    Setting(
        "image.bit_depth",
        0,
        "Significant bits of 16-bit images, 8 to 16 (0 = from each frame's maximum)",
        0,
        16,
    ),
    Setting(
        "image.max_pixels",
        _DECODE.max_pixels,
        "Largest image accepted, width x height pixels (checked before decoding; default DCI 4K)",
        1,
        2**31 - 1,
    ),
)
SETTINGS_BY_NAME = {s.name: s for s in SETTINGS}
PIPELINE_SETTINGS = tuple(s for s in SETTINGS if s.scope == "pipeline")
NODE_SETTINGS = tuple(s for s in SETTINGS if s.scope == "node")
#: Parameters every ROS 2 node has, or that rclpy reads itself; a parameter file may hold them.
ROS_PARAMETER_NAMES = ("use_sim_time", "start_type_description_service")
