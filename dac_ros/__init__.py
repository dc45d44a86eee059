"""dac_ros: feature matching between consecutive frames with the Double Asynchronous Competitor.

The algorithm core imports numpy and OpenCV only; the ROS adapters (``dac_ros.node``,
``dac_ros.bags``) live in their own modules, and the generated message classes in
``dac_ros.msg`` (``Correspondences``, ``OcclusionMaps``).

Public API (imported on first use, so ``import dac_ros.msg`` stays light):

- :func:`match_images` -- two images in, a :class:`PairResult` out;
- :class:`FrameMatcher` -- the stateful frame-to-frame matcher, :class:`PairResult`;
- :func:`match`, :class:`DacConfig`, :class:`DacResult` -- the DAC network;
  :func:`match_with_refit` -- DAC, the epipolar geometry of its matches, DAC again under it
  (:mod:`dac_ros.epipolar_refit`);
- :func:`detect`, :class:`SusanConfig`, :class:`SusanFeatures` -- the SUSAN detector (as the
  pipeline detects), :class:`Detector` -- what the pipeline needs of a detector;
- :func:`compute_attributes`, :class:`AttributeConfig` -- the attribute vectors;
- :func:`pipeline_config`, :class:`PipelineConfig` -- settings by their flat names;
- :func:`imgmsg_to_gray`, :func:`compressed_to_gray` (:mod:`dac_ros.image_codec`, no ROS),
  :func:`numpy_to_imgmsg` (:mod:`dac_ros.ros_messages`) -- image messages <-> numpy,
  without cv_bridge.

Examples
--------
>>> import numpy as np, dac_ros
>>> rng = np.random.default_rng(0)
>>> texture = np.kron(rng.integers(0, 2, (60, 80)) * 200 + 20, np.ones((8, 8))).astype(np.uint8)
>>> result = dac_ros.match_images(texture, np.roll(texture, 3, axis=1))
>>> moved = result.keypoints2[result.matches[:, 1]] - result.keypoints1[result.matches[:, 0]]
>>> bool(np.all(np.abs(moved - [3, 0]) <= 1))  # every match follows the 3 px shift
True
"""

from __future__ import annotations

import importlib
import pkgutil

__version__ = "0.1.0"

# The source tree first on sys.path (make test-fast) finds the generated messages
# (dac_ros.msg, built by the package build, not kept in the tree) in the installed copy.
__path__ = pkgutil.extend_path(__path__, __name__)

_EXPORTS = {
    "match_images": "pipeline",
    "FrameMatcher": "pipeline",
    "PairResult": "pipeline",
    "match": "dac",
    "DacConfig": "dac",
    "DacResult": "dac",
    "match_with_refit": "epipolar_refit",
    "detect": "susan",
    "SusanConfig": "susan",
    "SusanFeatures": "susan",
    "Detector": "detector",
    "compute_attributes": "attributes",
    "AttributeConfig": "attributes",
    "pipeline_config": "config",
    "PipelineConfig": "config",
    "imgmsg_to_gray": "image_codec",
    "compressed_to_gray": "image_codec",
    "numpy_to_imgmsg": "ros_messages",
}
__all__ = sorted(_EXPORTS)


def __getattr__(name: str) -> object:
    if name in _EXPORTS:
        value = getattr(importlib.import_module(f".{_EXPORTS[name]}", __name__), name)
        globals()[name] = value
        return value
    raise AttributeError(f"module 'dac_ros' has no attribute {name!r}")


def __dir__() -> list[str]:
    return sorted(set(globals()) | set(_EXPORTS))
