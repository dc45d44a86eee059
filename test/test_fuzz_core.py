"""Property-based fuzzing of the core's public API (hypothesis): ``dac.match``,
``susan.susan_features``, ``compute_attributes`` and ``FrameMatcher.process`` over
small, empty, degenerate and shifted inputs.

Hypothesis chooses the scenario (sizes, layout, shift, settings, a seed); a seeded NumPy
generator fills in the values, so examples stay cheap and every run is the same (the
profiles in conftest.py are derandomised, without an example database). Each property is
what any valid output satisfies; non-finite inputs must raise ``ValueError``.
This file also runs without the JIT and with ``NUMBA_BOUNDSCHECK=1`` (test_kernel_checks.py),
where compiled code would otherwise read past an array silently.
"""

import cv2
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from dac_ros import dac, susan
from dac_ros.attributes import AttributeConfig, attributes_seen_from, compute_attributes
from dac_ros.config import pipeline_config
from dac_ros.pipeline import FrameMatcher
from dac_ros.prior import MODES
from dac_ros.testing import assert_dac_result_valid

PIPELINE = pipeline_config()
WIDTH, HEIGHT = 640, 480

LAYOUTS = ("uniform", "coincident", "duplicated", "border", "outside", "one_cell", "line")
SHIFTS = (0.0, 3.0, 60.0, 639.0, 5000.0)


def _positions(rng, layout: str, n: int) -> np.ndarray:
    """(n, 2) px in one of LAYOUTS over a WIDTH x HEIGHT frame."""
    if layout == "coincident":
        return np.tile(rng.uniform([0, 0], [WIDTH, HEIGHT]), (n, 1))
    if layout == "duplicated":
        base = rng.uniform([0, 0], [WIDTH, HEIGHT], (max(n // 3, 1), 2))
        return base[rng.integers(0, len(base), n)]
    if layout == "border":
        corners = np.array([[0, 0], [WIDTH - 1, 0], [0, HEIGHT - 1], [WIDTH - 1, HEIGHT - 1]])
        return corners[rng.integers(0, 4, n)] + rng.uniform(-1e-9, 1e-9, (n, 2))
    if layout == "outside":
        return rng.choice([-0.5, -1e-6, WIDTH - 0.5, WIDTH + 1e-6], (n, 2))
    if layout == "one_cell":
        return rng.uniform(100, 100.01, (n, 2))
    if layout == "line":
        return np.c_[rng.uniform(0, WIDTH, n), np.full(n, 200.0)]
    return rng.uniform([0, 0], [WIDTH, HEIGHT], (n, 2))


def _feature_sets(seed: int, n1: int, n2: int, layout: str, shift: float, columns: int):
    """Positions and attribute vectors of two images: image 2 partly a shifted copy of 1."""
    rng = np.random.default_rng(seed)
    pos1 = _positions(rng, layout, n1)
    pos2 = _positions(rng, layout, n2)
    if n1:
        copied = rng.random(n2) < 0.7
        pos2[copied] = pos1[rng.integers(0, n1, copied.sum())] + shift * rng.standard_normal(2)
    extra1 = rng.normal(0, 0.3, (n1, columns))
    extra2 = rng.normal(0, 0.3, (n2, columns))
    coordinates = PIPELINE.attributes.coordinate_weight / 50.0
    return (
        pos1,
        np.hstack([pos1 * coordinates, extra1]),
        pos2,
        np.hstack([pos2 * coordinates, extra2]),
    )


small_sizes = st.integers(0, 50)


@given(
    seed=st.integers(0, 2**32 - 1),
    n1=small_sizes,
    n2=small_sizes,
    layout=st.sampled_from(LAYOUTS),
    shift=st.sampled_from(SHIFTS),
    columns=st.sampled_from([0, 1, 12]),
)
def test_dac_match_on_small_and_degenerate_sets(seed, n1, n2, layout, shift, columns):
    pos1, attr1, pos2, attr2 = _feature_sets(seed, n1, n2, layout, shift, columns)
    result = dac.match(pos1, attr1, pos2, attr2, config=PIPELINE.dac)
    assert_dac_result_valid(result, n1, n2)
    again = dac.match(pos1, attr1, pos2, attr2, config=PIPELINE.dac)
    np.testing.assert_array_equal(result.matches, again.matches)


@pytest.mark.jit_only
@settings(max_examples=4)
@given(
    seed=st.integers(0, 2**32 - 1),
    n1=st.integers(500, 2000),
    n2=st.integers(500, 2000),
    layout=st.sampled_from(("uniform", "duplicated", "line", "one_cell")),
    shift=st.sampled_from(SHIFTS),
)
def test_dac_match_on_large_sets(seed, n1, n2, layout, shift):
    pos1, attr1, pos2, attr2 = _feature_sets(seed, n1, n2, layout, shift, 12)
    assert_dac_result_valid(dac.match(pos1, attr1, pos2, attr2, config=PIPELINE.dac), n1, n2)


@given(
    seed=st.integers(0, 2**32 - 1),
    which=st.sampled_from(["pos1", "attr1", "pos2", "attr2"]),
    bad=st.sampled_from([np.nan, np.inf, -np.inf]),
    n=st.integers(1, 20),
)
def test_dac_match_refuses_non_finite_inputs(seed, which, bad, n):
    arrays = dict(
        zip(("pos1", "attr1", "pos2", "attr2"), _feature_sets(seed, n, n, "uniform", 3.0, 2))
    )
    rng = np.random.default_rng(seed)
    target = arrays[which]
    target[rng.integers(0, n), rng.integers(0, target.shape[1])] = bad
    with pytest.raises(ValueError, match=f"{which} contains NaN or inf"):
        dac.match(**arrays, config=PIPELINE.dac)


def _image(seed: int, kind: str, height: int, width: int) -> np.ndarray:
    rng = np.random.default_rng(seed)
    if kind == "constant":
        return np.full((height, width), rng.integers(0, 256), np.uint8)
    if kind == "dark":  # a few grey levels of noise around black
        return rng.integers(0, 4, (height, width)).astype(np.uint8)
    if kind == "checker":
        rows, cols = np.indices((height, width))
        return np.where((rows // 4 + cols // 4) % 2, 220, 30).astype(np.uint8)
    if kind == "dot":
        image = np.full((height, width), 20, np.uint8)
        image[rng.integers(0, height), rng.integers(0, width)] = 255
        return image
    return rng.integers(0, 256, (height, width)).astype(np.uint8)


IMAGE_KINDS = ("constant", "dark", "checker", "dot", "noise")
tiny = st.integers(1, 8)
small = st.integers(1, 64)
#: A small image of one of IMAGE_KINDS (see _image), down to 1 x 1.
SMALL_IMAGE = {
    "seed": st.integers(0, 2**32 - 1),
    "kind": st.sampled_from(IMAGE_KINDS),
    "height": st.one_of(tiny, small),
    "width": st.one_of(tiny, small),
}
detect_settings = st.fixed_dictionaries(
    {
        "mode": st.sampled_from(susan.MODES),
        "nms": st.sampled_from([5, 7]),
        "max_features": st.sampled_from([None, 0, 1, 7, 300]),
        "min_distance": st.sampled_from([0.0, 1.0, 5.0, 100.0]),
        "presmooth": st.sampled_from([0.0, 2.0]),
        "auto_threshold": st.sampled_from([0.0, 2.75]),
        "subpixel": st.booleans(),
    }
)


@given(**SMALL_IMAGE, sigma=st.sampled_from([1.0, 1.5, 2.0, 2.5]))
def test_presmoothing_equals_opencvs_gaussian(seed, kind, height, width, sigma):
    from dac_ros.kernels import gaussian

    gray = _image(seed, kind, height, width)
    before = gray.copy()
    expected = cv2.GaussianBlur(gray, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101)
    np.testing.assert_array_equal(gaussian.gaussian_blur(gray, sigma), expected)
    if min(height, width) > 2 * gaussian.HALF_WIDTH and sigma <= 2.0:  # the own passes
        weights = gaussian.fixed_point_weights(sigma)
        np.testing.assert_array_equal(gaussian._blur_13(gray, weights), expected)
    np.testing.assert_array_equal(gray, before)


@given(
    seed=st.integers(0, 2**32 - 1),
    kind=st.sampled_from(IMAGE_KINDS + ("smooth",)),
    height=st.integers(11, 40),
    width=st.integers(78, 160),
    t=st.floats(1.0, 60.0),
    mode=st.sampled_from(["full", "quick"]),
)
def test_vector_corner_kernel_equals_the_scalar_one(seed, kind, height, width, t, mode):
    if kind == "smooth":  # ramps and blobs: USANs of every size
        gray = cv2.GaussianBlur(_image(seed, "noise", height, width), (0, 0), 2.0)
    else:
        gray = _image(seed, kind, height, width)
    vector = susan.corner_response(gray, t, mode=mode, kernel="vector")
    np.testing.assert_array_equal(
        vector, susan.corner_response(gray, t, mode=mode, kernel="scalar")
    )


@given(
    seed=st.integers(0, 2**32 - 1),
    kind=st.sampled_from(IMAGE_KINDS),
    height=st.one_of(tiny, small),
    width=st.one_of(tiny, small),
    options=detect_settings,
)
def test_susan_detect_on_tiny_flat_and_noisy_images(seed, kind, height, width, options):
    gray = _image(seed, kind, height, width)
    original = gray.copy()
    features = susan.susan_features(gray, **options)
    np.testing.assert_array_equal(gray, original)  # inputs are never modified
    n = len(features)
    assert features.xy.shape == (n, 2) and features.response.shape == (n,)
    assert features.usan_area.shape == (n,) and features.centroid_offset.shape == (n, 2)
    assert np.all(np.isfinite(features.xy)) and np.all(features.response > 0)
    assert np.all((features.xy >= -0.5) & (features.xy <= [width - 0.5, height - 0.5]))
    if options["max_features"] is not None:
        assert n <= options["max_features"]
    if kind == "constant" or min(height, width) <= 8:
        assert n == 0  # no corner without contrast, nor where the mask does not fit


@given(
    **SMALL_IMAGE,
    max_features=st.sampled_from([None, 1, 7, 300]),
    presmooth=st.sampled_from([0.0, 2.0]),
    mode=st.sampled_from(["full", "quick"]),
)
def test_good_features_on_tiny_flat_and_noisy_images(
    seed, kind, height, width, max_features, presmooth, mode
):
    from dac_ros.good_features import GoodFeatures

    gray = _image(seed, kind, height, width)
    original = gray.copy()
    detector = GoodFeatures(
        susan=susan.SusanConfig(max_features=max_features, presmooth=presmooth, mode=mode)
    )
    features = detector.detect(gray)
    np.testing.assert_array_equal(gray, original)
    n = len(features)
    assert features.xy.shape == (n, 2) and features.usan_area.shape == (n,)
    assert np.all(detector.inside(features.xy, gray.shape))  # SUSAN can describe each
    assert np.all(
        np.diff(features.response) <= 1e-6 * max(1.0, float(features.response.max(initial=0)))
    )
    assert np.all(np.isfinite(features.centroid_offset))
    if max_features is not None:
        assert n <= max_features
    if kind == "constant":
        assert n == 0


@given(**SMALL_IMAGE, count=st.integers(0, 30), mode=st.sampled_from(["full", "quick"]))
def test_susan_features_at_inside_the_border_and_refused_beyond(
    seed, kind, height, width, count, mode
):
    gray = _image(seed, kind, height, width)
    rng = np.random.default_rng(seed)
    xy = rng.uniform([-3, -3], [width + 3, height + 3], (count, 2))
    inside = susan.inside_mask_border(xy, gray.shape, mode)
    features = susan.features_at(gray, xy[inside], t=10, mode=mode)
    np.testing.assert_array_equal(features.xy, xy[inside].astype(np.float32))
    assert np.all((features.usan_area >= 1) & (features.usan_area <= 37))
    assert np.all(features.response >= 0) and np.all(np.isfinite(features.centroid_offset))
    if not inside.all():
        with pytest.raises(ValueError, match="px inside"):
            susan.features_at(gray, xy, t=10, mode=mode)


@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 40),
    m=st.integers(0, 40),
    spread=st.sampled_from([0.0, 3.0, 50.0, 1e4]),
    distance=st.sampled_from([0.5, 2.0, 7.0]),
)
def test_spacing_kernels_equal_the_brute_force(seed, n, m, spread, distance):
    from dac_ros.kernels.susan_kernels import near_any, spaced_after

    rng = np.random.default_rng(seed)
    points = rng.uniform(0, spread, (n, 2)) + rng.integers(0, 2, (n, 2))  # ties included
    others = rng.uniform(0, spread, (m, 2))
    gaps = np.linalg.norm(points[:, None] - others[None], axis=2)
    np.testing.assert_array_equal(
        near_any(points, others, distance),
        (gaps < distance).any(axis=1) if m else np.zeros(n, bool),
    )
    everything = np.concatenate([others, points])
    kept, expected = list(range(m)), []
    for index in range(m, m + n):
        if all(np.linalg.norm(everything[index] - everything[k]) >= distance for k in kept):
            kept.append(index)
            expected.append(index)
    np.testing.assert_array_equal(spaced_after(everything, m, distance), expected)


def _local_median_by_numpy(points, sites, vectors, k, radius, skip_coincident):
    """The reference: every distance, sorted by (squared distance, index), np.median."""
    from dac_ros.kernels.neighbours import COINCIDENT_PX

    median, count = np.zeros((len(points), 2)), np.zeros(len(points), np.int64)
    taken = np.full((len(points), k), -1, np.int64)
    for p, point in enumerate(points):
        dx, dy = (sites - point).T
        d2 = dx * dx + dy * dy  # (as the kernel: the same rounding at the radius)
        near = d2 <= radius * radius
        if skip_coincident:
            near &= d2 > COINCIDENT_PX**2
        index = np.flatnonzero(near)
        index = index[np.lexsort((index, d2[index]))][:k]
        count[p] = len(index)
        taken[p, : len(index)] = index
        if len(index):
            median[p] = np.median(vectors[index], axis=0)
    return median, count, taken


@given(
    seed=st.integers(0, 2**32 - 1),
    n=st.integers(0, 40),
    m=st.integers(0, 60),
    layout=st.sampled_from(LAYOUTS),
    shift=st.sampled_from(SHIFTS),
    k=st.integers(1, 8),
    radius=st.sampled_from([0.0, 1.0, 40.0, 1e5]),
    skip_coincident=st.booleans(),
)
def test_local_median_equals_numpys(seed, n, m, layout, shift, k, radius, skip_coincident):
    from dac_ros.kernels.neighbours import local_median

    rng = np.random.default_rng(seed)
    sites = np.round(_positions(rng, layout, m), int(rng.integers(0, 3)))  # ties included
    points = _positions(rng, layout, n) + shift * rng.standard_normal(2)
    if n and m:
        points[: min(n, m) // 2] = sites[: min(n, m) // 2]  # queries at sites
    if n and rng.random() < 0.2:
        points[0] = np.nan  # no neighbours, no error
    vectors = rng.normal(0, 5, (m, 2))
    median, count, taken = local_median(
        points, sites, vectors, k, radius, skip_coincident, with_sites=True
    )
    expected_median, expected_count, expected_taken = _local_median_by_numpy(
        points, sites, vectors, k, radius, skip_coincident
    )
    np.testing.assert_array_equal(count, expected_count)
    np.testing.assert_array_equal(taken, expected_taken)
    np.testing.assert_allclose(median, expected_median, rtol=0, atol=1e-12)
    plain = local_median(points, sites, vectors, k, radius, skip_coincident)
    np.testing.assert_array_equal(plain[0], median)


@pytest.mark.parametrize(
    "sites, neighbours, radius, match",
    [
        (np.array([[0.0, np.nan]]), 3, 1.0, "sites must be finite"),
        (np.zeros((1, 2)), 0, 1.0, "neighbours >= 1"),
        (np.zeros((1, 2)), 3, -1.0, "radius >= 0"),
        (np.zeros((1, 2)), 3, np.nan, "radius >= 0"),
    ],
)
def test_local_median_refuses_bad_arguments(sites, neighbours, radius, match):
    from dac_ros.kernels.neighbours import local_median

    with pytest.raises(ValueError, match=match):
        local_median(np.zeros((2, 2)), sites, np.zeros((len(sites), 2)), neighbours, radius, False)
    with pytest.raises(ValueError, match="2 sites but 1 vectors"):
        local_median(np.zeros((2, 2)), np.zeros((2, 2)), np.zeros((1, 2)), 3, 1.0, False)


#: Two small frames of any kinds and points anywhere, guessed near or far from their origins:
#: the track alignment's scenario.
TWO_FRAMES = {
    "seed": st.integers(0, 2**32 - 1),
    "kinds": st.lists(st.sampled_from(IMAGE_KINDS), min_size=2, max_size=2),
    "height": st.one_of(tiny, small),
    "width": st.one_of(tiny, small),
    "count": st.integers(0, 30),
    "spread": st.sampled_from([0.0, 3.0, 1e4]),
}


@given(**TWO_FRAMES)
def test_track_alignment_on_small_flat_and_noisy_frames(seed, kinds, height, width, count, spread):
    from dac_ros.tracks import aligned_positions

    before, now = (_image(seed + k, kind, height, width) for k, kind in enumerate(kinds))
    rng = np.random.default_rng(seed)
    origins = rng.uniform([0, 0], [width, height], (count, 2))
    expected = origins + rng.normal(0, spread, (count, 2))
    found = aligned_positions(before, now, origins, expected)
    assert found.shape == (count, 2)
    assert np.array_equal(np.isnan(found[:, 0]), np.isnan(found[:, 1]))


@given(
    **TWO_FRAMES,
    motion=st.sampled_from(["none", "shift", "wild"]),
    max_features=st.sampled_from([1, 10, 1000]),
)
def test_the_aligned_rescue_on_small_flat_and_noisy_frames_with_any_basis(
    seed, kinds, height, width, count, spread, motion, max_features
):
    """The rescue ahead (detection worker) with a basis of any positions, ages, shifts and
    motion: consistent outputs, the budget held, the basis parallel to the features.
    """
    from dac_ros.config import pipeline_config
    from dac_ros.tracks import AlignmentBasis, aligned_rescue

    before, now = (_image(seed + k, kind, height, width) for k, kind in enumerate(kinds))
    rng = np.random.default_rng(seed)
    homography = {
        "none": None,
        "shift": np.array([[1.0, 0, 2.5], [0, 1, -1.5], [0, 0, 1]]),
        "wild": rng.normal(0, 1, (3, 3)),
    }[motion]
    basis = AlignmentBasis(
        before,
        rng.uniform([0, 0], [width, height], (count, 2)),
        rng.integers(1, 5, count).astype(np.uint32),
        rng.normal(0, spread, (count, 2)),
        homography,
        0.033,
        0,
        None,
    )
    config = pipeline_config({"susan.max_features": max_features})
    smoothed = config.susan.presmoothed(now)
    detected = config.susan.detect(smoothed, presmoothed=True)
    features, own, alignment = aligned_rescue(
        now, smoothed, detected, basis, config, stamp_ns=33_000_000
    )
    assert len(features) <= max_features
    assert own.xy.shape == (len(features), 2) and own.ages.shape == (len(features),)
    assert own.displacement.shape == (len(features), 2) and np.all(own.ages >= 1)
    np.testing.assert_array_equal(own.xy, features.xy.astype(np.float64))
    assert alignment.found.shape == alignment.origins.shape


@given(
    seed=st.integers(0, 2**32 - 1),
    kind=st.sampled_from(IMAGE_KINDS),
    height=st.one_of(tiny, small),
    width=st.one_of(tiny, small),
    count=st.integers(0, 40),
    paper=st.booleans(),
)
def test_compute_attributes_at_borders_and_just_outside(seed, kind, height, width, count, paper):
    gray = _image(seed, kind, height, width)
    rng = np.random.default_rng(seed)
    xy = rng.choice([-0.5, 0.0, 0.25, width - 1.0, width - 0.5], (count, 2))
    xy[:, 1] = rng.choice([-0.5, 0.0, 0.75, height - 1.0, height - 0.5], count)
    features = susan.SusanFeatures(
        xy.astype(np.float32),
        np.ones(count, np.float32),
        np.full(count, 20.0, np.float32),
        np.zeros((count, 2), np.float32),
    )
    config = AttributeConfig.paper() if paper else PIPELINE.attributes
    attributes = compute_attributes(gray, features, config)
    assert attributes.shape == (count, len(config.column_names()))
    assert np.all(np.isfinite(attributes))


@given(
    seed=st.integers(0, 2**32 - 1),
    kind=st.sampled_from(IMAGE_KINDS),
    height=st.one_of(tiny, small),
    width=st.one_of(tiny, small),
    count=st.integers(0, 30),
    angle=st.floats(-180, 180),
    scale=st.floats(0.01, 100),
    shift=st.floats(-1e4, 1e4),
    perspective=st.floats(-0.05, 0.05),
    paper=st.booleans(),
)
def test_attributes_seen_from_any_homography_stay_finite_and_in_the_frame(
    seed, kind, height, width, count, angle, scale, shift, perspective, paper
):
    """Frames of any size, features anywhere on them, rotations, huge and tiny scales, far
    shifts and perspective: finite vectors, unit or empty patches, the input untouched (run
    bounds-checked by test_kernel_checks.py: no sample outside the frame).
    """
    gray = _image(seed, kind, height, width)
    rng = np.random.default_rng(seed)
    xy = np.column_stack(
        [rng.uniform(-0.5, width - 0.5, count), rng.uniform(-0.5, height - 0.5, count)]
    )
    features = susan.SusanFeatures(
        xy.astype(np.float32),
        np.ones(count, np.float32),
        np.full(count, 20.0, np.float32),
        rng.normal(size=(count, 2)).astype(np.float32),
    )
    config = (
        AttributeConfig.paper(names=AttributeConfig.paper().names + ("patch",))
        if paper
        else PIPELINE.attributes
    )
    raw = compute_attributes(gray, features, config)
    before = raw.copy()
    c, s = scale * np.cos(np.radians(angle)), scale * np.sin(np.radians(angle))
    motion = np.array([[c, -s, shift], [s, c, -shift], [perspective, -perspective, 1.0]])
    try:
        seen = attributes_seen_from(gray, features, raw, motion, config)
    except ValueError as error:  # only for a motion that is singular
        assert "invertible" in str(error)
        return
    np.testing.assert_array_equal(raw, before)
    if not np.all(np.isfinite(seen)):  # a point mapped to infinity by the perspective
        assert np.any(np.abs(xy @ motion[2, :2] + 1.0) < 1e-6) or not np.all(
            np.isfinite(np.linalg.inv(motion))
        )
        return
    names = config.column_names()
    if "patch[0]" in names:
        norms = np.linalg.norm(seen[:, names.index("patch[0]") :], axis=1)
        assert np.all((np.abs(norms - 1) < 1e-6) | (norms == 0))


def test_compute_attributes_refuses_non_finite_positions():
    features = susan.SusanFeatures(
        np.array([[3.0, np.nan]], np.float32),
        np.ones(1, np.float32),
        np.ones(1, np.float32),
        np.zeros((1, 2), np.float32),
    )
    with pytest.raises(ValueError, match="feature positions must be finite"):
        compute_attributes(np.zeros((16, 16), np.uint8), features)


@settings(max_examples=25)
@given(
    seed=st.integers(0, 2**32 - 1),
    height=st.sampled_from([1, 7, 12, 48, 120]),
    width=st.sampled_from([1, 5, 12, 64, 160]),
    kinds=st.lists(st.sampled_from(IMAGE_KINDS), min_size=2, max_size=4),
    shift=st.sampled_from([0, 1, 5, 40]),
    max_features=st.sampled_from([1, 50, 300]),
    prior=st.sampled_from(MODES),
)
def test_frame_matcher_on_streams_of_small_flat_and_shifted_frames(
    seed, height, width, kinds, shift, max_features, prior
):
    config = pipeline_config({"susan.max_features": max_features, "prior.mode": prior})
    matcher = FrameMatcher(config)
    for k, kind in enumerate(kinds):
        frame = np.roll(_image(seed, kind, height, width), k * shift, axis=1)
        pair = matcher.process(frame, k * 33_000_000)
        if k == 0:
            assert pair is None
            continue
        assert_dac_result_valid(pair.dac, len(pair.keypoints1), len(pair.keypoints2))
        assert len(pair.keypoints2) <= max_features  # rescued corners replace weak ones
        for keypoints in (pair.keypoints1, pair.keypoints2):
            assert np.all((keypoints >= -0.5) & (keypoints <= [width - 0.5, height - 0.5]))
        assert pair.track_ids2.shape == (len(pair.keypoints2),)


@pytest.mark.jit_only
@settings(max_examples=4)
@given(
    seed=st.integers(0, 2**32 - 1),
    kinds=st.lists(st.sampled_from(("noise", "checker", "dark")), min_size=2, max_size=3),
    shift=st.sampled_from([0, 3, 40]),
    max_features=st.integers(500, 2000),
)
def test_frame_matcher_on_full_frames_with_large_sets(seed, kinds, shift, max_features):
    matcher = FrameMatcher(pipeline_config({"susan.max_features": max_features}))
    for k, kind in enumerate(kinds):
        pair = matcher.process(
            np.roll(_image(seed, kind, HEIGHT, WIDTH), k * shift, axis=1), k * 33_000_000
        )
        if pair is not None:
            assert_dac_result_valid(pair.dac, len(pair.keypoints1), len(pair.keypoints2))
