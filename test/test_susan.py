"""SUSAN: exact corners on synthetic shapes, noise recall, edgels, reference rules, bad input."""

import time

import cv2
import numpy as np
import pytest

from dac_ros import susan, susan_response
from dac_ros.kernels import susan_kernels, usan_vector


def square_image():
    img = np.full((60, 60), 40, np.uint8)
    img[20:40, 15:45] = 200
    return img, np.array([(15, 20), (44, 20), (15, 39), (44, 39)], float)


def squares_grid():
    img = np.full((200, 200), 60, np.uint8)
    corners = []
    for i in range(4):
        for j in range(4):
            y0, x0 = 15 + 45 * i, 15 + 45 * j
            img[y0 : y0 + 25, x0 : x0 + 25] = 180
            corners += [(x0, y0), (x0 + 24, y0), (x0, y0 + 24), (x0 + 24, y0 + 24)]
    return img, np.array(corners, float)


def nearest(a, b):
    """For each row of a, distance to the nearest row of b."""
    return np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2).min(axis=1)


@pytest.mark.parametrize("mode", ["full", "quick"])
def test_square_has_exactly_its_four_corners(mode):
    img, truth = square_image()
    found = susan.susan_features(img, mode=mode)
    assert len(found) == 4
    assert nearest(truth, found.xy).max() <= 1.0
    assert found.xy.dtype == np.float32 and found.xy.shape == (4, 2)


def test_l_shape_has_its_five_convex_and_one_concave_corner():
    img = np.full((80, 80), 30, np.uint8)
    img[15:65, 15:35] = 210  # vertical bar
    img[45:65, 15:65] = 210  # horizontal foot
    # Geometric vertices between pixels; the concave one is found on the dark side.
    truth = np.array(
        [(14.5, 14.5), (34.5, 14.5), (34.5, 44.5), (64.5, 44.5), (64.5, 64.5), (14.5, 64.5)]
    )
    found = susan.susan_features(img)
    assert len(found) == 6
    assert nearest(truth, found.xy).max() <= 1.0


@pytest.mark.parametrize("mode", ["full", "quick"])
def test_checkerboard_corners_lie_on_grid_vertices(mode):
    img = np.full((100, 100), 128, np.uint8)
    for i in range(4):
        for j in range(4):
            img[20 + 15 * i : 35 + 15 * i, 20 + 15 * j : 35 + 15 * j] = 30 if (i + j) % 2 else 220
    found = susan.susan_features(img, mode=mode)
    vertices = np.array([(19.5 + 15 * a, 19.5 + 15 * b) for a in range(5) for b in range(5)])
    outline = np.array([v for v in vertices if v[0] in (19.5, 79.5) or v[1] in (19.5, 79.5)])
    # Every detection sits on a vertex; the 16 outline vertices (4 corners, 12 T-junctions)
    # are all found. Interior X-junctions have a symmetric USAN (centroid at the nucleus),
    # which SUSAN does not report.
    assert nearest(found.xy, vertices).max() <= 1.0
    assert nearest(outline, found.xy).max() <= 1.0
    assert len(found) == 16


def test_noisy_squares_recall_and_spurious_rate():
    img, truth = squares_grid()
    hits = spurious = detections = 0
    for seed in range(10):
        noisy = np.clip(img + np.random.default_rng(seed).normal(0, 5, img.shape), 0, 255)
        found = susan.susan_features(noisy.astype(np.uint8))
        hits += int((nearest(truth, found.xy) <= 1.5).sum())
        spurious += int((nearest(found.xy, truth) > 1.5).sum())
        detections += len(found)
    recall, spurious_rate = hits / (10 * len(truth)), spurious / detections
    assert recall >= 0.95, recall
    assert spurious_rate <= 0.05, spurious_rate


def test_flat_and_straight_edges_give_no_corners():
    assert len(susan.susan_features(np.full((50, 50), 99, np.uint8))) == 0
    half = np.zeros((50, 50), np.uint8)
    half[:, 25:] = 200
    assert len(susan.susan_features(half)) == 0
    assert len(susan.susan_features(half, mode="quick")) == 0


def test_edgels_lie_on_a_disc_boundary_all_around_and_thin_to_one_pixel():
    yy, xx = np.mgrid[0:80, 0:80]
    radius = 25
    disc = np.where((xx - 40) ** 2 + (yy - 40) ** 2 <= radius**2, 200, 50).astype(np.uint8)
    edgels = susan.susan_features(disc, mode="edges")
    dist = np.hypot(edgels.xy[:, 0] - 40, edgels.xy[:, 1] - 40)
    assert np.abs(dist - radius).max() <= 1.0
    angles = np.degrees(np.arctan2(edgels.xy[:, 1] - 40, edgels.xy[:, 0] - 40)) % 360
    assert len(np.unique((angles // 10).astype(int))) == 36  # every 10-degree sector

    def neighbour_counts(points):
        grid = np.zeros(disc.shape, bool)
        grid[points[:, 1], points[:, 0]] = True
        return np.array([grid[y - 1 : y + 2, x - 1 : x + 2].sum() - 1 for x, y in points])

    # After susan_thin the circle is a closed one-pixel curve: every edgel has exactly two
    # 8-neighbours. Without thinning, NMS alone leaves it two pixels thick in places.
    thin = edgels.xy.astype(int)
    assert np.all(neighbour_counts(thin) == 2)
    thick = susan.edge_points(disc, susan.edge_response(disc), thin=False)
    assert len(thick) > len(thin) and neighbour_counts(thick).max() > 2


def reference_corner_response(gray, t=20, g=1850, full=True):
    """Straight numpy transcription of susan2l.c susan_corners / susan_corners_quick."""
    lut = susan.brightness_lut(t).astype(np.int64)
    h, w = gray.shape
    border = 5 if full else 7
    img = gray.astype(np.int64)
    out = np.zeros((h, w), np.int32)
    ring = susan.MASK_OFFSETS[np.any(susan.MASK_OFFSETS != 0, axis=1)]
    for i in range(border, h - border):
        for j in range(border, w - border):
            c = lut[np.abs(img[i + ring[:, 1], j + ring[:, 0]] - img[i, j])]
            n = 100 + c.sum()
            if n >= g:
                continue
            if full:
                x, y = int(c @ ring[:, 0]), int(c @ ring[:, 1])
                if x * x + y * y <= (n * n) // 2:
                    continue
                total = 0
                for k in (1, 2, 3):
                    if y * y < x * x:
                        v = np.float32(k) * (np.float32(y) / np.float32(abs(x)))
                        r, cc = (
                            i + int(np.floor(v + 0.5) if v >= 0 else np.ceil(v - 0.5)),
                            j + k * np.sign(x),
                        )
                    else:
                        v = np.float32(k) * (np.float32(x) / np.float32(abs(y)))
                        r, cc = (
                            i + k * np.sign(y),
                            j + int(np.floor(v + 0.5) if v >= 0 else np.ceil(v - 0.5)),
                        )
                    total += lut[abs(img[r, cc] - img[i, j])]
                if total <= 290:
                    continue
            out[i, j] = g - n
    return out


@pytest.mark.parametrize("kernel", ["scalar", "vector"])
@pytest.mark.parametrize("full", [True, False])
@pytest.mark.parametrize("t, presmooth", [(20, 0.0), (6, 2.0)])  # the reference; the pipeline's
def test_response_equals_a_plain_transcription_of_the_reference(full, t, presmooth, kernel):
    import cv2
    from skimage.data import gravel

    gray = gravel()[200:264, 150:246]
    if presmooth:
        gray = cv2.GaussianBlur(gray, (0, 0), presmooth, borderType=cv2.BORDER_REFLECT_101)
    expected = reference_corner_response(gray, t=t, full=full)
    got = susan.corner_response(gray, t, mode="full" if full else "quick", kernel=kernel)
    np.testing.assert_array_equal(got, expected)
    assert (expected > 0).sum() > 50  # the patch is textured enough to test something


@pytest.mark.parametrize("t", [2.0, 2.75, 4.4, 5.7, 9.0, 12.5, 17.0, 20.0, 31.0, 60.0, 120.0])
def test_similarity_steps_sum_to_the_brightness_table(t):
    from dac_ros.kernels.usan_vector import similarity_steps

    lut = susan.brightness_lut(t)
    steps, drops = similarity_steps(lut)
    k = np.arange(256)
    rebuilt = (drops[None, :].astype(int) * (k[:, None] <= steps[None, :])).sum(axis=1)
    np.testing.assert_array_equal(rebuilt, lut)
    assert np.all(np.diff(steps.astype(int)) > 0) and np.all(drops > 0)
    from dac_ros.kernels import usan_vector  # its ring, from which the IR is generated, is SUSAN's

    assert tuple(map(tuple, susan_kernels.RING.tolist())) == usan_vector._RING


@pytest.mark.parametrize("picture", ["camera", "brick", "grass"])
def test_vector_and_scalar_kernels_give_equal_maps_on_real_images(picture):
    from skimage import data

    image = getattr(data, picture)()
    rng = np.random.default_rng(5)
    corners = 0
    # widths from one chunk (64 + 2 borders: 74 full, 78 quick) to several chunks, the last
    # overlapping the one before
    for width, height in ((74, 20), (78, 31), (75, 24), (139, 40), (333, 57)):
        y, x = rng.integers(0, image.shape[0] - height), rng.integers(0, image.shape[1] - width)
        for presmooth in (0.0, 2.0):
            gray = susan._smoothed(
                np.ascontiguousarray(image[y : y + height, x : x + width]), presmooth
            )
            for t in (3.0, susan.contrast_threshold(gray, 2.75), 11.0, 20.0, 45.0):
                for mode in ("full", "quick")[: 1 if width < 78 else 2]:
                    vector = susan.corner_response(gray, t, mode=mode, kernel="vector")
                    scalar = susan.corner_response(gray, t, mode=mode, kernel="scalar")
                    np.testing.assert_array_equal(
                        vector,
                        scalar,
                        err_msg=f"{width}x{height} presmooth {presmooth} t {t} {mode}",
                    )
                    corners += int((scalar > 0).sum())
    assert corners > 1000  # the maps compared hold corners, not only zeros


def _band_maps(gray, t, full, similarity):
    from dac_ros.kernels import usan_vector

    h, w = gray.shape
    border = 5 if full else 7
    steps, drops = usan_vector.similarity_steps(susan.brightness_lut(t))
    maps = (
        np.zeros(gray.shape, np.int32),
        np.zeros(gray.shape, np.int16),
        np.zeros(gray.shape, np.int16),
        np.zeros((h, usan_vector.chunk_count(border, w - border)), np.uint64),
    )
    usan_vector.corner_rows(
        gray,
        steps,
        drops,
        1850,
        full,
        *maps,
        (border, h - border),
        (border, w - border),
        similarity=similarity,
    )
    return maps


@pytest.mark.skipif(usan_vector.BYTE_SHUFFLE is None, reason="no x86 byte shuffle on this CPU")
@pytest.mark.parametrize("picture", ["camera", "grass"])
def test_looked_up_similarity_equals_the_summed_steps(picture):
    """Both ways of computing c(k) in the vector kernel give the same map, moments and masks,
    at thresholds whose tables take one shuffle (16 entries) and two (32).
    """
    from skimage import data

    image = np.ascontiguousarray(getattr(data, picture)()[150:270, 100:433])
    corners = 0
    for presmooth in (0.0, 2.0):
        gray = susan._smoothed(image, presmooth)
        for t in (2.0, 4.4, 7.9, 11.6, 12.0, 20.0, 24.0):
            table = usan_vector.similarity_table(
                *usan_vector.similarity_steps(susan.brightness_lut(t))
            )
            assert len(table) // 4 == (16 if t <= 11.6 else 32)
            for full in (True, False):
                looked_up = _band_maps(gray, t, full, "table")
                summed = _band_maps(gray, t, full, "steps")
                for a, b in zip(looked_up, summed, strict=True):
                    np.testing.assert_array_equal(a, b, err_msg=f"t {t} full {full}")
                corners += int((summed[0] > 0).sum())
    assert corners > 1000  # the maps compared hold corners, not only zeros


def test_similarity_table_is_the_brightness_table():
    from dac_ros.kernels import usan_vector

    for t in (2.0, 4.4, 11.6, 12.0, 24.0, 25.0):
        lut = susan.brightness_lut(t)
        table = usan_vector.similarity_table(*usan_vector.similarity_steps(lut))
        if t == 25.0:  # c(31) > 0: too wide to look up
            assert table is None and lut[31] > 0
            continue
        lanes = table.reshape(-1, 4, 16)
        assert np.all(lanes == lanes[:, :1])  # the same entries in every 16-byte lane
        np.testing.assert_array_equal(lanes[:, 0].ravel(), lut[: len(lanes) * 16])
        assert lut[len(lanes) * 16 - 1] == 0  # the clamped index reads a 0


@pytest.mark.child
@pytest.mark.jit_only
@pytest.mark.skipif(usan_vector.BYTE_SHUFFLE is None, reason="no x86 byte shuffle on this CPU")
@pytest.mark.parametrize(
    "cpu, features, shuffle",
    [
        ("haswell", "+avx2,+ssse3", "llvm.x86.avx2.pshuf.b"),
        ("core2", "+ssse3", "llvm.x86.ssse3.pshuf.b.128"),
        ("x86-64", "+sse2", "none"),
    ],
)
def test_vector_kernel_on_narrower_cpus(tmp_path, cpu, features, shuffle):
    """Compiled for an AVX2, an SSSE3 and a plain x86-64 CPU (numba's target settings, in a
    child process), the vector kernel takes that CPU's shuffle, or the summed steps, and its
    maps equal the scalar kernel's; each only where this CPU has what it compiles for.
    """
    import os
    import subprocess
    import sys

    from numba.core.codegen import get_host_cpu_features

    host = set(get_host_cpu_features().split(","))
    if not set(features.split(",")) <= host:
        pytest.skip(f"this CPU lacks {features}")

    script = (
        "import numpy as np\n"
        "from skimage import data\n"
        "from dac_ros import susan\n"
        "from dac_ros.kernels import usan_vector\n"
        "gray = np.ascontiguousarray(data.camera()[100:220, 50:400])\n"
        "for t in (3.0, 7.9, 20.0, 24.0):\n"
        "    for mode in ('full', 'quick'):\n"
        "        vector = susan.corner_response(gray, t, mode=mode, kernel='vector')\n"
        "        scalar = susan.corner_response(gray, t, mode=mode, kernel='scalar')\n"
        "        assert np.array_equal(vector, scalar), (t, mode)\n"
        "        assert (scalar > 0).sum() > 20\n"
        "print((usan_vector.BYTE_SHUFFLE or ('none',))[0])\n"
    )
    env = {
        **os.environ,
        "NUMBA_CPU_NAME": cpu,
        "NUMBA_CPU_FEATURES": features,
        "NUMBA_CACHE_DIR": str(tmp_path / "numba"),
    }
    done = subprocess.run(
        [sys.executable, "-c", script], env=env, capture_output=True, text=True, timeout=600
    )
    assert done.returncode == 0, done.stderr[-3000:]
    assert done.stdout.split() == [shuffle]


@pytest.mark.parametrize("mode", ["full", "quick"])
@pytest.mark.parametrize("subpixel", [False, True])
def test_features_read_from_the_map_equal_a_fresh_sum(mode, subpixel):
    """The detector reads each corner's USAN area and centroid from the vector kernel's maps
    (compiled); they equal the USAN summed again at the corner, and the sub-pixel positions
    the NumPy parabola fit on the response map.
    """
    from skimage.data import astronaut

    gray = cv2.cvtColor(astronaut(), cv2.COLOR_RGB2GRAY)[100:300, 100:420].copy()
    config = susan.SusanConfig(mode=mode, subpixel=subpixel)
    features = config.detect(gray)
    assert len(features) > 200
    smoothed = config.presmoothed(gray)
    response = susan.corner_response(smoothed, features.threshold, mode=mode, kernel="scalar")
    # the same corners, in the same order, on the pixel grid
    pixels = susan.SusanConfig(mode=mode, subpixel=False).detect(gray).xy.astype(np.int64)
    cols, rows = pixels.T
    moments = susan_response.usan_moments_at(
        smoothed, rows, cols, susan.brightness_lut(features.threshold)
    )
    np.testing.assert_array_equal(features.usan_area, (moments[:, 0] / 100.0).astype(np.float32))
    np.testing.assert_array_equal(
        features.centroid_offset, (moments[:, 1:] / moments[:, :1]).astype(np.float32)
    )
    np.testing.assert_array_equal(features.response, 1850 - moments[:, 0])
    np.testing.assert_array_equal(features.response, response[rows, cols])
    expected = pixels + (susan._subpixel_offsets(response, pixels) if subpixel else 0.0)
    np.testing.assert_array_equal(features.xy, expected.astype(np.float32))
    if subpixel:
        assert (features.xy != np.rint(features.xy)).mean() > 0.2  # shifted: measured 0.26


@pytest.mark.parametrize("sigma", [1.0, 2.0])
def test_presmoothing_is_opencvs_gaussian_bit_for_bit(sigma):
    """The detector's own Gaussian equals cv2.GaussianBlur on real frames, on the sizes where
    it runs, and where it hands over to OpenCV (small frames, wider kernels).
    """
    from skimage import data

    from dac_ros.kernels import gaussian

    weights = gaussian.fixed_point_weights(2.0)  # OpenCV 5.1: 1 2 7 16 31 45 52 45 31 ...
    assert weights is not None and weights.sum() == 256 and weights[6] == weights.max()
    assert gaussian.fixed_point_weights(3.0) is None  # 19 taps: OpenCV's
    frames = [cv2.cvtColor(data.astronaut(), cv2.COLOR_RGB2GRAY), data.camera(), data.grass()]
    frames += [frame[:13, :13].copy() for frame in frames] + [frames[1][:12, :300].copy()]
    frames += [np.ascontiguousarray(data.brick()[::3, ::5])]  # odd sizes
    for gray in frames:
        expected = cv2.GaussianBlur(gray, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101)
        np.testing.assert_array_equal(gaussian.gaussian_blur(gray, sigma), expected)
        np.testing.assert_array_equal(susan._smoothed(gray, sigma), expected)
    extremes = np.zeros((40, 50), np.uint8)
    extremes[::2] = 255  # the largest sums each pass holds
    np.testing.assert_array_equal(
        gaussian._blur_13(extremes, gaussian.fixed_point_weights(sigma)),
        cv2.GaussianBlur(extremes, (0, 0), sigma, borderType=cv2.BORDER_REFLECT_101),
    )


def test_vector_kernel_refuses_what_it_cannot_read():
    from dac_ros.kernels import usan_vector

    gray = np.zeros((30, 80), np.uint8)
    steps, drops = usan_vector.similarity_steps(susan.brightness_lut(10))
    maps = (
        np.zeros(gray.shape, np.int32),
        np.zeros(gray.shape, np.int16),
        np.zeros(gray.shape, np.int16),
        np.zeros((30, 2), np.uint64),
    )
    for rows, columns in (
        ((2, 20), (5, 75)),
        ((5, 28), (5, 75)),
        ((5, 20), (5, 78)),
        ((5, 20), (10, 70)),
        ((5, 20), (2, 70)),
    ):
        with pytest.raises(ValueError, match="band rows"):
            usan_vector.corner_rows(gray, steps, drops, 1850, True, *maps, rows, columns)
    with pytest.raises(ValueError, match="masks must be"):
        usan_vector.corner_rows(
            gray,
            steps,
            drops,
            1850,
            True,
            *maps[:3],
            np.zeros((30, 1), np.uint64),
            (5, 25),
            (5, 75),
        )
    with pytest.raises(ValueError, match="response must be"):
        usan_vector.corner_rows(
            gray,
            steps,
            drops,
            1850,
            True,
            np.zeros((30, 80), np.int64),
            *maps[1:],
            (5, 25),
            (5, 75),
        )
    wide = usan_vector.similarity_steps(susan.brightness_lut(45))  # c(31) > 0
    with pytest.raises(ValueError, match="similarity look-up needs"):
        usan_vector.corner_rows(gray, *wide, 1850, True, *maps, (5, 25), (5, 75), "table")
    with pytest.raises(ValueError, match="similarity table is"):
        usan_vector.corner_rows(
            gray, steps, drops, 1850, True, *maps, (5, 25), (5, 75), np.zeros(32, np.uint8)
        )
    with pytest.raises(ValueError, match="similarity must be"):
        usan_vector.corner_rows(gray, steps, drops, 1850, True, *maps, (5, 25), (5, 75), "lut")
    with pytest.raises(ValueError, match="vector kernel needs"):
        susan.corner_response(np.zeros((30, 60), np.uint8), 10, kernel="vector")
    with pytest.raises(ValueError, match="kernel must be"):
        susan.corner_response(gray, 10, kernel="simd")


def test_lut_is_the_reference_truncated_table():
    lut = susan.brightness_lut(20)
    assert lut[0] == 100 and lut[20] == 36 and lut[255] == 0
    assert np.all(np.diff(lut.astype(int)) <= 0)


def test_nms_tie_rule_keeps_the_earlier_pixel_in_raster_order():
    response = np.zeros((20, 20), np.int32)
    response[10, 10] = response[10, 11] = 50  # same row: the left one wins (7x7)
    response[5, 5] = response[6, 5] = 30  # same column: the upper one wins
    assert susan.corner_peaks(response, 7).tolist() == [[5, 5], [10, 10]]


def test_five_by_five_suppression_uses_the_reference_listing():
    response = np.zeros((20, 20), np.int32)
    response[10, 10] = response[10, 11] = 50  # (0,+1) is strict in FIVE_SUPP: right one wins
    assert susan.corner_peaks(response, 5).tolist() == [[11, 10]]


def test_shifted_image_gives_shifted_corners_and_same_usan_attributes():
    img, _ = square_image()
    base = susan.susan_features(img)
    shifted = susan.susan_features(np.roll(np.roll(img, 3, axis=0), -2, axis=1))
    order_a, order_b = np.lexsort(base.xy.T), np.lexsort(shifted.xy.T)
    np.testing.assert_array_equal(shifted.xy[order_b], base.xy[order_a] + [-2, 3])
    np.testing.assert_array_equal(shifted.usan_area[order_b], base.usan_area[order_a])
    np.testing.assert_array_equal(shifted.centroid_offset[order_b], base.centroid_offset[order_a])


def test_usan_attributes_of_a_square_corner():
    img, _ = square_image()
    found = susan.susan_features(img)
    # At a convex 90-degree corner about a quarter of the mask is similar to the nucleus,
    # and the centroid points into the square.
    assert np.all((found.usan_area > 6) & (found.usan_area < 14))
    top_left = np.argmin(found.xy.sum(axis=1))
    assert np.all(found.centroid_offset[top_left] > 0.5)


def test_max_features_keeps_the_strongest_and_min_distance_spaces_them():
    img, _ = squares_grid()
    everything = susan.susan_features(img)
    strongest = susan.susan_features(img, max_features=10)
    assert len(strongest) == 10
    assert np.all(np.diff(everything.response) <= 0)
    np.testing.assert_array_equal(strongest.xy, everything.xy[:10])
    spaced = susan.susan_features(img, min_distance=30)
    pairwise = np.linalg.norm(spaced.xy[:, None] - spaced.xy[None], axis=2)
    assert pairwise[np.triu_indices(len(spaced), 1)].min() >= 30
    dropped = everything.xy[nearest(everything.xy, spaced.xy) > 0]
    assert len(dropped) > 0 and nearest(dropped, spaced.xy).max() < 30


@pytest.mark.parametrize(
    "min_distance, max_features", [(8.0, None), (2.5, None), (8.0, 40), (0.5, None), (15.0, 7)]
)
def test_min_distance_spacing_equals_the_greedy_definition(min_distance, max_features):
    """susan._select's grid pass against the plain greedy loop, strongest first (ties in raster
    order): keep a point unless a kept one lies closer than min_distance.
    """
    rng = np.random.default_rng(int(min_distance * 10))
    points = rng.integers(0, [300, 200], (2000, 2))
    strength = rng.integers(0, 50, 2000).astype(np.float32)  # many ties
    order = np.lexsort((points[:, 0], points[:, 1], -strength))
    kept: list[int] = []
    for index in order:
        if np.all(((points[kept] - points[index]) ** 2).sum(axis=1) >= min_distance**2):
            kept.append(index)
    expected = np.array(kept[:max_features] if max_features else kept)
    np.testing.assert_array_equal(
        susan._select(points, strength, max_features, min_distance), expected
    )


@pytest.mark.parametrize("shape", [(0, 0), (5, 5), (10, 40), (11, 11)])
def test_empty_and_tiny_images_give_empty_results(shape):
    for mode in ("full", "quick", "edges"):
        found = susan.susan_features(np.zeros(shape, np.uint8), mode=mode)
        assert len(found) == 0 and found.xy.shape == (0, 2)


@pytest.mark.parametrize(
    "bad,match",
    [
        (np.zeros((10, 10), np.float32), "dtype uint8"),
        (np.zeros((10, 10, 3), np.uint8), "2-D"),
        ([[1, 2], [3, 4]], "numpy array"),
    ],
)
def test_wrong_input_raises_value_error(bad, match):
    with pytest.raises(ValueError, match=match):
        susan.susan_features(bad)


def test_wrong_parameters_raise_value_error():
    img, _ = square_image()
    with pytest.raises(ValueError, match="mode"):
        susan.susan_features(img, mode="harris")
    with pytest.raises(ValueError, match="5 or 7"):
        susan.susan_features(img, nms=3)
    with pytest.raises(ValueError, match="t must be > 0"):
        susan.susan_features(img, t=0)


def _camera(size=320):
    import cv2
    from skimage.data import camera

    return cv2.resize(camera(), (size, size), interpolation=cv2.INTER_AREA)


def test_image_contrast_follows_the_gain_and_ignores_the_offset():
    gray = _camera()
    base = susan.image_contrast(gray)
    assert 1.0 < base < 30.0
    half = (gray.astype(np.float64) * 0.5 + 60).round().astype(np.uint8)
    assert susan.image_contrast(half) == pytest.approx(base / 2, rel=0.05)
    assert susan.image_contrast(np.full((50, 50), 90, np.uint8)) == 0.0
    assert (
        susan.contrast_threshold(np.full((50, 50), 90, np.uint8), 3.0)
        == susan.AUTO_THRESHOLD_RANGE[0]
    )


@pytest.mark.jit_only
def test_auto_threshold_keeps_the_corners_of_a_half_contrast_exposure():
    """A fixed t loses nearly every corner when the contrast halves; the automatic one halves
    with it and keeps the count and most positions (the rest move by the coarser grey levels);
    an offset of the grey levels changes nothing.
    """
    gray = _camera()
    half = (gray.astype(np.float64) * 0.5 + 30).round().astype(np.uint8)
    settings = dict(presmooth=2.0, max_features=None)
    fixed, fixed_half = (susan.susan_features(g, t=15, **settings) for g in (gray, half))
    auto, auto_half = (
        susan.susan_features(g, auto_threshold=3.0, **settings) for g in (gray, half)
    )
    assert len(fixed) > 50 and len(fixed_half) < 0.1 * len(fixed)
    assert auto_half.threshold == pytest.approx(auto.threshold / 2, rel=0.05)
    assert 0.8 * len(auto) <= len(auto_half) <= 1.2 * len(auto)
    assert (nearest(auto.xy, auto_half.xy) <= 1.5).mean() >= 0.5
    darker = susan.susan_features(half - np.uint8(30), auto_threshold=3.0, **settings)
    np.testing.assert_array_equal(darker.xy, auto_half.xy)
    np.testing.assert_array_equal(
        susan.susan_features(gray, t=auto.threshold, **settings).xy, auto.xy
    )
    config = susan.SusanConfig(auto_threshold=3.0, presmooth=2.0)
    assert config.threshold_for(gray) == auto.threshold


@pytest.mark.jit_only
def test_subpixel_positions_follow_a_fractional_shift_better_than_pixels():
    import cv2

    gray = _camera()
    errors = {}
    for subpixel in (False, True):
        found = []
        for shift in ((0.4, 0.3), (0.25, -0.35), (-0.45, 0.1)):
            moved = cv2.warpAffine(
                gray,
                np.float32([[1, 0, shift[0]], [0, 1, shift[1]]]),
                gray.shape[::-1],
                flags=cv2.INTER_CUBIC,
                borderMode=cv2.BORDER_REFLECT,
            )
            a, b = (
                susan.susan_features(g, t=10, presmooth=2.0, max_features=300, subpixel=subpixel).xy
                for g in (gray, moved)
            )
            distance = nearest(a + np.float32(shift), b)
            found.append(distance[distance < 1.5])
        errors[subpixel] = np.concatenate(found)
    assert len(errors[True]) >= len(errors[False]) > 200
    assert np.median(errors[True]) < 0.9 * np.median(errors[False]), errors
    plain = susan.susan_features(gray, t=10, presmooth=2.0, max_features=300)
    refined = susan.susan_features(gray, t=10, presmooth=2.0, max_features=300, subpixel=True)
    np.testing.assert_array_equal(plain.xy, np.round(plain.xy))
    assert np.abs(refined.xy - plain.xy).max() <= 0.5
    np.testing.assert_array_equal(plain.response, refined.response)


def test_new_parameters_are_checked():
    img, _ = square_image()
    with pytest.raises(ValueError, match="auto_threshold"):
        susan.susan_features(img, auto_threshold=-1)


def test_responses_computed_in_blocks_equal_one_pass_and_a_passed_deadline_stops_them(monkeypatch):
    from dac_ros import budget
    from dac_ros.budget import OverBudget

    monkeypatch.setattr(budget, "BLOCK", 97)  # small blocks, so the test runs without the JIT
    BLOCK = budget.BLOCK
    rng = np.random.default_rng(21)
    gray = cv2.GaussianBlur(rng.integers(0, 256, (60, 70), dtype=np.uint8), (3, 3), 1.0)
    lut = susan.brightness_lut(20)
    candidates = susan_response.corner_candidates(gray, lut, susan.CORNER_G, 5)
    assert len(candidates) > 3 * BLOCK  # several blocks
    one_pass = np.zeros(gray.shape, np.int32)
    one_pass.ravel()[candidates] = susan_kernels.corner_responses(
        gray.ravel(),
        lut,
        int(susan.CORNER_G),
        candidates,
        susan_response.offsets_for(gray.shape[1], susan_kernels.RING),
        gray.shape[1],
        True,
    )
    assert np.array_equal(susan.corner_response(gray, 20), one_pass)
    response = susan.edge_response(gray, 20)
    rows, cols = np.nonzero(response[4:-4, 4:-4] > 0)
    rows, cols = rows + 4, cols + 4
    assert rows.size > 3 * BLOCK
    keep, _ = susan_response._edge_maxima(gray, response, rows, cols, 20, susan.EDGE_G)
    points = susan.edge_points(gray, response, 20, thin=False)
    assert np.array_equal(points, np.stack([cols[keep], rows[keep]], axis=1))
    for mode in susan.MODES:
        with pytest.raises(OverBudget):
            susan.susan_features(gray, mode=mode, deadline=time.perf_counter() - 1.0)


def test_fill_lowers_the_automatic_threshold_on_a_sparse_frame_only():
    """A faint, small frame gives fewer corners than max_features at the contrast rule's t:
    detection is redone with t lowered by fill_factor (at most fill_steps times), finding
    more of the corners a lower t allows; a frame with enough corners keeps its t; a fixed
    t and the reference settings are never lowered.
    """
    from skimage import data

    rich = cv2.resize(data.grass(), (320, 240), interpolation=cv2.INTER_AREA)
    faint = (cv2.resize(data.camera(), (224, 144), interpolation=cv2.INTER_AREA) // 2 + 60).astype(
        np.uint8
    )
    plain = susan.SusanConfig(max_features=300, fill_steps=0)
    filled = susan.SusanConfig(max_features=300, fill_steps=3, fill_factor=0.85)
    t0 = plain.threshold_for(faint)
    before, after = plain.detect(faint), filled.detect(faint)
    assert len(before) < 300 and before.threshold == pytest.approx(t0)
    steps = round(np.log(after.threshold / t0) / np.log(0.85))
    assert 1 <= steps <= 3 and after.threshold == pytest.approx(t0 * 0.85**steps)
    assert len(after) > len(before)
    # exactly the features of a detection at the lowered t
    again = susan.SusanConfig(
        max_features=300, auto_threshold=0.0, t=after.threshold, fill_steps=0
    ).detect(faint)
    np.testing.assert_array_equal(again.xy, after.xy)
    # enough corners: the same t and features
    assert len(plain.detect(rich)) == 300
    np.testing.assert_array_equal(filled.detect(rich).xy, plain.detect(rich).xy)
    # a fixed t stays as it is; so does the reference's
    fixed = susan.SusanConfig(max_features=300, auto_threshold=0.0, t=25.0, fill_steps=3)
    assert fixed.detect(faint).threshold == 25.0
    assert susan.SusanConfig.reference().fill_steps == 0
    for bad in ({"fill_steps": -1}, {"fill_factor": 1.0}, {"fill_factor": 0.0}):
        with pytest.raises(ValueError, match="fill_"):
            susan.SusanConfig(**bad)
