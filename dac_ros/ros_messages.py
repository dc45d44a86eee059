"""Build the dac_ros/msg messages from a pipeline result (ROS adapter: imports the messages)."""

from __future__ import annotations

import array

import numpy as np

from .pipeline import PairResult


def _f32(values) -> array.array:
    return array.array("f", np.ascontiguousarray(values, np.float32).tobytes())


def _typed(code: str, values, dtype) -> array.array:
    return array.array(code, np.ascontiguousarray(values, dtype).tobytes())


def states(occluded: np.ndarray, matched_indices: np.ndarray) -> np.ndarray:
    """Per-feature OcclusionMaps state: OCCLUDED 0, MATCHED 1, UNCONFIRMED 2."""
    state = np.full(len(occluded), 2, np.uint8)
    state[matched_indices] = 1
    state[occluded] = 0
    return state


def pair_to_messages(result: PairResult, header, previous_stamp, processing_time_ms=None):
    """``(Correspondences, OcclusionMaps)`` for one pair.

    ``header`` is the current image's ``std_msgs/Header``; ``previous_stamp`` the previous
    image's ``builtin_interfaces/Time``.
    """
    from dac_ros.msg import Correspondences, OcclusionMaps

    dac = result.dac
    k1, k2 = result.keypoints1, result.keypoints2
    corr = Correspondences()
    corr.header = header
    corr.previous_stamp = previous_stamp
    corr.previous_sequence, corr.current_sequence = result.sequence1, result.sequence2
    corr.reset_before = bool(result.reset_before)
    corr.image_width, corr.image_height = result.image_size
    corr.previous_x, corr.previous_y = _f32(k1[:, 0]), _f32(k1[:, 1])
    corr.current_x, corr.current_y = _f32(k2[:, 0]), _f32(k2[:, 1])
    corr.match_previous = _typed("I", dac.matches[:, 0], np.uint32)
    corr.match_current = _typed("I", dac.matches[:, 1], np.uint32)
    corr.match_distance = _f32(dac.distances)
    corr.epochs = int(dac.epochs)
    corr.converged = bool(dac.converged)
    total = result.timings_ms.get("total", 0.0) if processing_time_ms is None else processing_time_ms
    corr.processing_time_ms = float(total)

    maps = OcclusionMaps()
    maps.header = header
    maps.previous_stamp = previous_stamp
    maps.previous_sequence, maps.current_sequence = result.sequence1, result.sequence2
    maps.previous_x, maps.previous_y = corr.previous_x, corr.previous_y
    maps.current_x, maps.current_y = corr.current_x, corr.current_y
    maps.previous_state = _typed("B", states(dac.occluded1, dac.matches[:, 0]), np.uint8)
    maps.current_state = _typed("B", states(dac.occluded2, dac.matches[:, 1]), np.uint8)
    maps.previous_winner = _typed("i", dac.state1, np.int32)
    maps.current_winner = _typed("i", dac.state2, np.int32)
    return corr, maps
