"""The detector interface: SUSAN behind it, and a second detector (goodFeaturesToTrack)
plugged in through one module and one settings row, detected, described and matched.
"""

import cv2
import numpy as np
import pytest

import dac_ros
from dac_ros import susan
from dac_ros.config import pipeline_config
from dac_ros.detector import DETECTORS, Detector, detector_for
from dac_ros.good_features import GoodFeatures
from dac_ros.pipeline import FrameMatcher
from dac_ros.prior import transformed
from dac_ros.testing import astronaut_sequence, moved_pair

FRAME = astronaut_sequence(1, seed=8).frames[0]


def test_the_setting_names_the_detector_and_susan_is_the_default():
    assert pipeline_config().detector == susan.SusanConfig()
    config = pipeline_config({"detector": "good_features", "susan.max_features": 300})
    assert config.detector == GoodFeatures(susan=config.susan)
    assert config.detector.max_features == 300
    assert sorted(DETECTORS) == ["good_features", "susan"]
    with pytest.raises(
        ValueError, match=r"detector='harris' is not one of \['susan', 'good_features'\]"
    ):
        pipeline_config({"detector": "harris"})
    with pytest.raises(ValueError, match=r"susan\.mode must be 'full' or 'quick', got 'edges'"):
        pipeline_config({"detector": "good_features", "susan.mode": "edges"})
    with pytest.raises(ValueError, match="detector must be one of"):
        detector_for("sift", susan.SusanConfig())


def test_both_detectors_have_every_method_of_the_interface():
    members = [name for name in vars(Detector) if not name.startswith("_")]
    assert len(members) == 9, members
    for detector in (susan.SusanConfig(), GoodFeatures()):
        for name in members:
            assert hasattr(detector, name), (type(detector).__name__, name)
        coarse = detector.coarse(2.0, 150)
        assert type(coarse) is type(detector) and coarse.max_features == 150


def test_the_package_detect_is_the_pipelines_and_susan_features_smiths_program():
    """One name, one answer: ``dac_ros.detect`` and ``susan.detect`` detect as the pipeline
    does (its defaults); ``susan_features`` takes the settings one by one with susan2l.c's.
    """
    pipeline = pipeline_config().detector.detect(FRAME)
    for found in (dac_ros.detect(FRAME), susan.detect(FRAME)):
        np.testing.assert_array_equal(found.xy, pipeline.xy)
    assert len(pipeline) == 1000 and pipeline.threshold != 20.0
    reference = susan.detect(FRAME, susan.SusanConfig.reference())
    np.testing.assert_array_equal(reference.xy, susan.susan_features(FRAME).xy)
    assert reference.threshold == 20.0 and len(reference) != 1000


def test_good_features_are_opencvs_points_described_by_susan():
    detector = GoodFeatures()
    smoothed = detector.presmoothed(FRAME)
    np.testing.assert_array_equal(smoothed, susan.SusanConfig().presmoothed(FRAME))
    found = detector.detect(smoothed, presmoothed=True)
    border = susan.mask_border("full")
    inside = np.zeros(FRAME.shape, np.uint8)
    inside[border:-border, border:-border] = 255
    opencv = cv2.goodFeaturesToTrack(smoothed, 1000, 0.01, 7.0, mask=inside, blockSize=3)
    np.testing.assert_array_equal(found.xy, opencv.reshape(-1, 2))
    assert 500 <= len(found) < 1000  # this frame has fewer such points at 7 px (measured 651)
    eigen = cv2.cornerMinEigenVal(smoothed, 3)
    rows, cols = found.xy[:, 1].astype(int), found.xy[:, 0].astype(int)
    np.testing.assert_array_equal(found.response, eigen[rows, cols].astype(np.float32))
    assert np.all(np.diff(found.response) <= 1e-6 * found.response[0])  # strongest first
    threshold = detector.threshold_for(smoothed, presmoothed=True)
    described = susan.features_at(smoothed, found.xy, t=threshold)
    np.testing.assert_array_equal(found.usan_area, described.usan_area)
    np.testing.assert_array_equal(found.centroid_offset, described.centroid_offset)
    assert found.threshold == threshold
    # the attributes of the paper, all of them, from points SUSAN did not choose
    attributes = dac_ros.compute_attributes(FRAME, found, dac_ros.AttributeConfig.paper())
    assert attributes.shape[0] == len(found) and np.isfinite(attributes).all()


@pytest.mark.parametrize("shape", [(0, 0), (1, 1), (10, 10), (11, 200), (64, 64)])
def test_good_features_on_tiny_and_flat_images(shape):
    detector = GoodFeatures()
    for image in (np.zeros(shape, np.uint8), np.full(shape, 77, np.uint8)):
        found = detector.detect(image)
        assert len(found) == 0 and found.xy.shape == (0, 2)
    assert len(GoodFeatures(susan=susan.SusanConfig(max_features=0)).detect(FRAME)) == 0


@pytest.mark.jit_only
def test_the_pipeline_matches_good_features_in_a_stream_and_a_pair(monkeypatch):
    """The whole pipeline on OpenCV's points: detection, the track rescue (placed features
    described by SUSAN), DAC, the coarse pass of two images.
    """
    seq = astronaut_sequence(6, seed=8)
    matcher = FrameMatcher(pipeline_config({"detector": "good_features"}))
    right = links = 0
    for t, frame in enumerate(seq.frames):
        result = matcher.process(frame, t * 33_000_000)
        if result is None:
            first = GoodFeatures().detect(frame)
            continue
        if t == 1:
            np.testing.assert_array_equal(result.keypoints1, first.xy)
        ok = seq.correct(
            t - 1, result.keypoints1[result.matches[:, 0]], result.keypoints2[result.matches[:, 1]]
        )
        right, links = right + int(ok.sum()), links + len(ok)
    # Measured: 4091 correct of 4169 over five pairs (SUSAN's 1000 corners: 4813 of 4888).
    assert right >= 3800 and right / links >= 0.97, (right, links)
    coarse_calls = []
    real_coarse = GoodFeatures.coarse
    monkeypatch.setattr(
        GoodFeatures, "coarse", lambda self, *a: coarse_calls.append(a) or real_coarse(self, *a)
    )
    frame1, frame2, motion = moved_pair(100.0, 20.0, seed=3)
    pair = dac_ros.match_images(frame1, frame2, settings={"detector": "good_features"})
    i, j = pair.matches[:, 0], pair.matches[:, 1]
    error = np.linalg.norm(transformed(motion, pair.keypoints1[i]) - pair.keypoints2[j], axis=1)
    # Measured: 513 correct of 514 matches on 662 points.
    assert np.sum(error <= 3) >= 450 and np.mean(error <= 3) >= 0.98
    assert coarse_calls  # nothing predicted the motion: the coarse pass searched for it
