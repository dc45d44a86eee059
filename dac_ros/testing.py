"""Test and benchmark helpers: data with known answers (like ``numpy.testing``).

- :func:`astronaut_sequence`: scikit-image's astronaut seen by a moving camera with a moving
  occluder (:func:`dac_ros.synthetic_sequence.make_sequence`), exact motion known;
- :func:`synthetic_pair`, :func:`correct_rate`: the DAC paper's synthetic two-view protocol
  (sec. 3, Table 1);
- :func:`write_image_bag`: a rosbag2 of ``sensor_msgs/Image`` frames (sqlite3 or MCAP);
- :func:`write_ros1_image_bag`: the same frames as a ROS 1 ``.bag`` file;
- :func:`png_claiming`: a valid PNG header claiming any size, the shape of a "PNG bomb";
- :func:`assert_markers_match`: ``~/image_markers`` checked against the pair's messages;
- :func:`shifted_feature_sets`, :func:`assert_dac_result_valid`: small feature sets under a
  common shift, the shape that once drove DAC's gate out of bounds, and what any DAC result
  must satisfy.

scikit-image and rosbags are imported only by the helpers that need them.
"""

from __future__ import annotations

import zlib
from collections.abc import Iterable
from pathlib import Path

import cv2
import numpy as np

from .synthetic_sequence import SyntheticSequence, make_sequence

__all__ = [
    "assert_dac_result_valid",
    "assert_markers_match",
    "assert_track_ids_consistent",
    "astronaut_sequence",
    "correct_rate",
    "jpeg_with_hidden_frame",
    "moved_pair",
    "png_claiming",
    "shifted_feature_sets",
    "synthetic_pair",
    "write_image_bag",
    "write_ros1_image_bag",
]


def astronaut_sequence(n_frames: int, seed: int) -> SyntheticSequence:
    """The astronaut under a moving camera with a moving occluder, 640x480 mono8.

    Parameters
    ----------
    n_frames : int
    seed : int
        Seeds :func:`~dac_ros.synthetic_sequence.make_sequence`.

    Returns
    -------
    SyntheticSequence
    """
    from skimage.data import astronaut

    return make_sequence(cv2.cvtColor(astronaut(), cv2.COLOR_RGB2GRAY), n_frames, seed=seed)


def moved_pair(
    translation_px: float, rotation_deg: float, *, seed: int = 0, noise: float = 2.0
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Two 640x480 mono8 views of the astronaut, the second after a camera motion of exactly
    ``translation_px`` px (direction from ``seed``) and ``rotation_deg`` degrees about the
    frame centre, each with Gaussian noise of ``noise`` grey levels.

    Returns
    -------
    frame1, frame2 : (480, 640) uint8
    motion : (3, 3) float64
        Frame 1 px -> frame 2 px (exact, before the noise).
    """
    from skimage.data import astronaut

    source = cv2.cvtColor(astronaut(), cv2.COLOR_RGB2GRAY)
    rng = np.random.default_rng(seed)
    angle = rng.uniform(0, 2 * np.pi)
    view = np.asarray(cv2.getRotationMatrix2D((256.0, 256.0), 0.0, 1.25), np.float64)
    view[:, 2] += np.array([320.0, 240.0]) - 256.0
    view = np.vstack([view, [0, 0, 1]])
    motion = np.vstack([cv2.getRotationMatrix2D((320.0, 240.0), rotation_deg, 1.0), [0, 0, 1]])
    motion[:2, 2] += translation_px * np.array([np.cos(angle), np.sin(angle)])
    frames = []
    for homography in (view, motion @ view):
        frame = cv2.warpPerspective(
            source,
            homography,
            (640, 480),
            flags=cv2.INTER_LINEAR,
            borderMode=cv2.BORDER_REFLECT_101,
        ).astype(np.float64)
        frames.append(np.clip(frame + rng.normal(0, noise, frame.shape), 0, 255).astype(np.uint8))
    return frames[0], frames[1], motion


def synthetic_pair(
    n: int, seed: int, *, noise: float = 0.0, focal: float = 100.0, motion: float = 1.0
):
    """The paper's synthetic two views (sec. 3) of ``n`` random 3-D points.

    Points P = (x, y, z) with x, y uniform in [-5, 5] and z in [3, 10] are translated by
    ``motion * [2, 3, 1]`` and rotated by ``motion * 0.1`` rad about [0, 0, 1]; both sets are
    projected with a pinhole camera of focal length ``focal`` px (origin on the optical
    axis), and white Gaussian noise of ``noise`` px is added to every image point. View 2 is
    shuffled so that indices carry nothing.

    Parameters
    ----------
    n : int
        Number of points.
    seed : int
    noise : float
        Image noise, px.
    focal : float
        Focal length, px.
    motion : float
        Scale k of the motion (1 = the paper's).

    Returns
    -------
    pos1, pos2 : (n, 2) float
        Image points of both views, px.
    truth : (n,) int
        ``truth[i]`` is the index in view 2 of view 1's point i.
    """
    rng = np.random.default_rng(seed)
    points = np.column_stack([rng.uniform(-5, 5, n), rng.uniform(-5, 5, n), rng.uniform(3, 10, n)])
    angle = 0.1 * motion
    rotation = np.array(
        [[np.cos(angle), -np.sin(angle), 0], [np.sin(angle), np.cos(angle), 0], [0, 0, 1]]
    )
    moved = (points + motion * np.array([2.0, 3.0, 1.0])) @ rotation.T
    view1 = focal * points[:, :2] / points[:, 2:3]
    view2 = focal * moved[:, :2] / moved[:, 2:3]
    view1 = view1 + rng.normal(0, noise, view1.shape) if noise > 0 else view1
    view2 = view2 + rng.normal(0, noise, view2.shape) if noise > 0 else view2
    shuffle = rng.permutation(n)
    truth = np.empty(n, np.int64)
    truth[shuffle] = np.arange(n)
    return view1, view2[shuffle], truth


def correct_rate(matches: np.ndarray, truth: np.ndarray) -> float:
    """The paper's Table 1 measure: the fraction of all n points whose true correspondence
    is among the matches.

    Parameters
    ----------
    matches : (M, 2) int
        Pairs (i, j).
    truth : (n,) int
        From :func:`synthetic_pair`.

    Returns
    -------
    float in [0, 1]
    """
    if len(matches) == 0:
        return 0.0
    return float(np.sum(truth[matches[:, 0]] == matches[:, 1]) / len(truth))


def write_image_bag(
    path: str | Path,
    frames: Iterable[np.ndarray],
    *,
    topic: str = "/camera/image_raw",
    storage: str = "sqlite3",
    first_stamp_ns: int = 5_000_000_000,
    period_ns: int = 100_000_000,
    frame_id: str = "cam",
    corrupt_index: int | None = None,
    notes_topic: str | None = None,
    camera_info: dict | None = None,
    camera_info_topic: str | None = None,
    imu: tuple[np.ndarray, np.ndarray] | None = None,
    imu_topic: str = "/imu",
    log_delay_ns: int = 0,
) -> Path:
    """Write frames as mono8 ``sensor_msgs/Image`` records of a new rosbag2.

    Parameters
    ----------
    path : str or Path
        The bag folder to create.
    frames : iterable of (H, W) uint8
        Consumed one at a time (a generator keeps memory flat).
    topic, storage, frame_id
        Where and how: ``storage`` is "sqlite3" or "mcap".
    first_stamp_ns, period_ns : int
        Record k is stamped ``first_stamp_ns + k * period_ns`` (header and log time).
    corrupt_index : int, optional
        That record is cut to 40 bytes (undecodable).
    notes_topic : str, optional
        A ``std_msgs/String`` record on this topic accompanies each frame.
    camera_info : dict, optional
        ``{"k": 9 numbers, "d": [...], "distortion_model": str}``: a ``sensor_msgs/CameraInfo``
        record of the frame's stamp accompanies each frame, on ``camera_info_topic`` (default:
        beside ``topic``, ``/camera/camera_info`` for ``/camera/image_raw``).
    imu : (times (M,) ns, rates (M, 3) rad/s), optional
        ``sensor_msgs/Imu`` records on ``imu_topic`` (angular velocity only, stamped and
        logged at the times), written in log-time order among the frames.
    log_delay_ns : int
        Frames (and their camera_info) are logged this long after their stamp, as a
        recorder receives them after the exposure; the IMU is logged at its stamps.

    Returns
    -------
    Path
    """
    from rosbags.rosbag2 import StoragePlugin, Writer

    from .bags.inputs import typestore_with_dac_messages

    store = typestore_with_dac_messages()
    Image = store.types["sensor_msgs/msg/Image"]
    Header = store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    String = store.types["std_msgs/msg/String"]
    CameraInfo = store.types["sensor_msgs/msg/CameraInfo"]
    plugin = StoragePlugin.MCAP if storage == "mcap" else StoragePlugin.SQLITE3
    with Writer(path, version=9, storage_plugin=plugin) as writer:
        images = writer.add_connection(topic, Image.__msgtype__, typestore=store)
        notes = (
            writer.add_connection(notes_topic, String.__msgtype__, typestore=store)
            if notes_topic
            else None
        )
        infos = None
        if camera_info is not None:
            info_topic = camera_info_topic or topic.rsplit("/", 1)[0] + "/camera_info"
            infos = writer.add_connection(info_topic, CameraInfo.__msgtype__, typestore=store)
        write_imu_until = _imu_writer(writer, store, imu, imu_topic)
        for k, frame in enumerate(frames):
            stamp = first_stamp_ns + k * period_ns
            logged = stamp + log_delay_ns
            write_imu_until(logged)
            header = Header(
                stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id=frame_id
            )
            msg = _mono8_image(Image, header, frame)
            raw = store.serialize_cdr(msg, Image.__msgtype__)
            if k == corrupt_index:
                raw = raw[:40]
            writer.write(images, logged, raw)
            if notes is not None:
                writer.write(
                    notes,
                    logged,
                    store.serialize_cdr(String(data=f"frame {k}"), String.__msgtype__),
                )
            if infos is not None and camera_info is not None:
                writer.write(
                    infos, logged, _camera_info_cdr(store, header, frame.shape, camera_info)
                )
        write_imu_until(float("inf"))
    return Path(path)


def write_ros1_image_bag(
    path: str | Path,
    frames: Iterable[np.ndarray],
    *,
    topic: str = "/camera/image_raw",
    first_stamp_ns: int = 5_000_000_000,
    period_ns: int = 100_000_000,
) -> Path:
    """Write frames as mono8 ``sensor_msgs/Image`` records of a new ROS 1 bag file (ROS 1
    Noetic's message definitions), stamped as :func:`write_image_bag` stamps them.
    """
    from rosbags.rosbag1 import Writer
    from rosbags.typesys import Stores, get_typestore

    store = get_typestore(Stores.ROS1_NOETIC)
    Image, Header = store.types["sensor_msgs/msg/Image"], store.types["std_msgs/msg/Header"]
    Time = store.types["builtin_interfaces/msg/Time"]
    with Writer(Path(path)) as writer:
        images = writer.add_connection(topic, Image.__msgtype__, typestore=store)
        for k, frame in enumerate(frames):
            stamp = first_stamp_ns + k * period_ns
            header = Header(
                seq=k, stamp=Time(sec=stamp // 10**9, nanosec=stamp % 10**9), frame_id="cam"
            )
            msg = _mono8_image(Image, header, frame)
            writer.write(images, stamp, store.serialize_ros1(msg, Image.__msgtype__))
    return Path(path)


def _imu_writer(writer, store, imu: tuple[np.ndarray, np.ndarray] | None, topic: str):
    """``write_until(stamp_ns)``: writes the ``imu`` samples (times (M,) ns, rates (M, 3)
    rad/s) stamped up to ``stamp_ns`` not written yet, as ``sensor_msgs/Imu`` records on
    ``topic`` of ``writer`` (a rosbags Writer); none without ``imu``.
    """
    gyro, samples = None, []
    if imu is not None:
        gyro = writer.add_connection(topic, "sensor_msgs/msg/Imu", typestore=store)
        samples = list(zip(np.asarray(imu[0]).tolist(), np.asarray(imu[1]).tolist(), strict=True))

    def write_until(stamp_ns: float) -> None:
        while gyro is not None and samples and samples[0][0] <= stamp_ns:
            when, rate = samples.pop(0)
            writer.write(gyro, int(when), _imu_cdr(store, int(when), rate))

    return write_until


def _mono8_image(image_type, header, frame: np.ndarray):
    """A ``sensor_msgs/Image`` of the typestore's ``image_type`` holding ``frame`` (H, W) uint8."""
    return image_type(
        header=header,
        height=frame.shape[0],
        width=frame.shape[1],
        encoding="mono8",
        is_bigendian=0,
        step=frame.shape[1],
        data=np.ascontiguousarray(frame).reshape(-1),
    )


def _imu_cdr(store, when_ns: int, rate) -> bytes:
    """A serialized sensor_msgs/Imu of angular velocity ``rate`` (rad/s) at ``when_ns``, its
    orientation and acceleration unknown (zero covariances).
    """
    types = store.types
    Imu, Vector3 = types["sensor_msgs/msg/Imu"], types["geometry_msgs/msg/Vector3"]
    Header, Time = types["std_msgs/msg/Header"], types["builtin_interfaces/msg/Time"]
    x, y, z = rate
    unknown = np.zeros(9)
    sample = Imu(
        header=Header(stamp=Time(sec=when_ns // 10**9, nanosec=when_ns % 10**9), frame_id="imu"),
        orientation=types["geometry_msgs/msg/Quaternion"](x=0.0, y=0.0, z=0.0, w=1.0),
        orientation_covariance=unknown,
        angular_velocity=Vector3(x=x, y=y, z=z),
        angular_velocity_covariance=unknown,
        linear_acceleration=Vector3(x=0.0, y=0.0, z=0.0),
        linear_acceleration_covariance=unknown,
    )
    return store.serialize_cdr(sample, Imu.__msgtype__)


def _camera_info_cdr(store, header, shape: tuple[int, ...], camera_info: dict) -> bytes:
    """A serialized sensor_msgs/CameraInfo for frames of ``shape`` from ``camera_info`` (its
    ``k``, ``d`` and ``distortion_model``); P is K beside a zero column.
    """
    CameraInfo = store.types["sensor_msgs/msg/CameraInfo"]
    RegionOfInterest = store.types["sensor_msgs/msg/RegionOfInterest"]
    k_matrix = np.asarray(camera_info["k"], np.float64)
    p_matrix = np.zeros(12)
    p_matrix[[0, 1, 2, 4, 5, 6, 8, 9, 10]] = k_matrix
    info = CameraInfo(
        header=header,
        height=shape[0],
        width=shape[1],
        distortion_model=camera_info["distortion_model"],
        d=np.asarray(camera_info["d"], np.float64),
        k=k_matrix,
        r=np.eye(3).reshape(-1),
        p=p_matrix,
        binning_x=0,
        binning_y=0,
        roi=RegionOfInterest(x_offset=0, y_offset=0, height=0, width=0, do_rectify=False),
    )
    return store.serialize_cdr(info, CameraInfo.__msgtype__)


def png_claiming(width: int, height: int) -> bytes:
    """A tiny PNG that claims to be huge: the shape of a "PNG bomb".

    Parameters
    ----------
    width, height : int
        What its IHDR header claims (the CRC is recomputed, so decoders trust it).

    Returns
    -------
    bytes
        A real 8x8 PNG otherwise (about 70 bytes).
    """
    data = bytearray(cv2.imencode(".png", np.zeros((8, 8), np.uint8))[1].tobytes())
    data[16:20], data[20:24] = width.to_bytes(4, "big"), height.to_bytes(4, "big")
    data[29:33] = zlib.crc32(bytes(data[12:29])).to_bytes(4, "big")
    return bytes(data)


def jpeg_with_hidden_frame(width: int, height: int) -> bytes:
    """A JPEG whose naive marker walk finds a 16x16 frame while libjpeg decodes another.

    After SOI comes ``FF 00`` with a length field: a walk that takes every ``FF xx`` for a
    marker segment jumps over the next part, while libjpeg skips ``FF 00`` as stuffed data and
    reads what follows. That part is a 16x16 JPEG whose frame header claims ``width`` x
    ``height`` (so libjpeg allocates that much); after it comes the real 16x16 JPEG.

    Returns
    -------
    bytes
        About 1.3 KB.
    """
    rng = np.random.default_rng(16)
    decoy = cv2.imencode(".jpg", rng.integers(0, 256, (16, 16), np.uint8))[1].tobytes()
    hidden = bytearray(decoy[2:])
    sof = hidden.index(b"\xff\xc0")
    hidden[sof + 5 : sof + 7] = height.to_bytes(2, "big")
    hidden[sof + 7 : sof + 9] = width.to_bytes(2, "big")
    return b"\xff\xd8\xff\x00" + (len(hidden) + 2).to_bytes(2, "big") + bytes(hidden) + decoy[2:]


def assert_markers_match(markers, correspondences, occlusion_maps) -> None:
    """Assert that the three ``ImageMarker`` messages of a pair (rclpy or rosbags) draw
    exactly that pair: one LINE_LIST segment per match from its previous to its current
    position, POINTS at the current frame's occluded and unconfirmed features, all stamped
    like the Correspondences message.

    Raises
    ------
    AssertionError
    """
    assert [(m.ns, m.id, m.type) for m in markers] == [
        ("matches", 0, 2),
        ("occluded", 1, 4),
        ("unconfirmed", 2, 4),
    ]
    stamp = correspondences.header.stamp
    assert all(
        (m.header.stamp.sec, m.header.stamp.nanosec) == (stamp.sec, stamp.nanosec) for m in markers
    )
    previous = np.column_stack([correspondences.previous_x, correspondences.previous_y])
    current = np.column_stack([correspondences.current_x, correspondences.current_y])
    segments = np.array([[p.x, p.y] for p in markers[0].points]).reshape(-1, 2, 2)
    matched = np.column_stack(
        [correspondences.match_previous, correspondences.match_current]
    ).astype(int)
    assert len(segments) == len(matched)
    np.testing.assert_allclose(segments[:, 0], previous[matched[:, 0]], atol=1e-4)
    np.testing.assert_allclose(segments[:, 1], current[matched[:, 1]], atol=1e-4)
    state = np.asarray(occlusion_maps.current_state)
    for marker, wanted in ((markers[1], 0), (markers[2], 2)):  # OCCLUDED, UNCONFIRMED
        points = np.array([[p.x, p.y] for p in marker.points]).reshape(-1, 2)
        np.testing.assert_allclose(points, current[state == wanted], atol=1e-4)


def assert_track_ids_consistent(correspondences) -> None:
    """Assert the track-id contract on consecutive ``Correspondences`` messages (rclpy or
    rosbags): ids parallel to the keypoints, unique, never 0; a matched current keypoint has
    its previous partner's id and a length one more; an unmatched one a new id and length 1;
    after a reset every previous id is new (born at ``previous_sequence``); and a message's
    previous ids are the current ids of the message before, unless ``reset_before``.
    """
    from .pipeline import TRACK_ID_STRIDE

    before = None
    for corr in correspondences:
        ids1 = np.asarray(corr.previous_track_ids, np.uint64)
        ids2 = np.asarray(corr.current_track_ids, np.uint64)
        lengths = np.asarray(corr.current_track_lengths, np.int64)
        m = np.column_stack(
            [np.asarray(corr.match_previous, np.int64), np.asarray(corr.match_current, np.int64)]
        )
        assert len(ids1) == len(corr.previous_x) and len(ids2) == len(corr.current_x)
        assert len(lengths) == len(ids2) and (lengths.min() >= 1 if len(lengths) else True)
        np.testing.assert_array_equal(ids2[m[:, 1]], ids1[m[:, 0]])
        assert len(np.unique(ids2)) == len(ids2) and not np.any(ids2 == 0)
        unmatched = np.setdiff1d(np.arange(len(ids2)), m[:, 1])
        assert np.all(lengths[unmatched] == 1)
        assert not set(ids2[unmatched].tolist()) & set(ids1.tolist())
        if corr.reset_before:
            np.testing.assert_array_equal(
                ids1,
                np.uint64(corr.previous_sequence) * np.uint64(TRACK_ID_STRIDE)
                + np.arange(1, len(ids1) + 1, dtype=np.uint64),
            )
        elif before is not None and corr.previous_sequence == before.current_sequence:
            np.testing.assert_array_equal(ids1, np.asarray(before.current_track_ids, np.uint64))
            seen = dict(
                zip(
                    np.asarray(before.current_track_ids).tolist(),
                    np.asarray(before.current_track_lengths).tolist(),
                    strict=True,
                )
            )
            for i, j in m:
                assert lengths[j] == seen[int(ids1[i])] + 1
        before = corr


def shifted_feature_sets(
    rng: np.random.Generator,
    n1: int,
    n2: int,
    *,
    size: tuple[int, int] = (640, 480),
    shift_sigma: float = 60.0,
    noise: float = 3.0,
    extra_columns: int = 12,
    coordinate_scale: float = 50.0 / 1.25,
    attribute_noise: float | None = None,
):
    """Two feature sets of one scene under a common shift (issue 21's trials).

    Image 1 has ``n1`` positions uniform in ``size`` (width, height) px; image 2 has ``n2``
    copies of randomly chosen image-1 points shifted by one N(0, ``shift_sigma``) offset plus
    N(0, ``noise``) px each, clipped to the frame. Attributes: the coordinates divided by
    ``coordinate_scale`` (the pipeline's x / 50 * 1.25), then ``extra_columns`` N(0, 0.3)
    drawn independently for both images, or with ``attribute_noise`` image 2's copied from
    its source point plus N(0, attribute_noise) (a scene whose points look alike in both).

    Returns
    -------
    pos1, attr1, pos2, attr2 : (n1, 2), (n1, 2 + extra), (n2, 2), (n2, 2 + extra) float64
    source : (n2,) int64
        The image-1 point each image-2 point was copied from.
    """
    width, height = size
    pos1 = rng.uniform([0, 0], [width, height], (n1, 2))
    shift = rng.normal(0, shift_sigma, 2)
    source = rng.integers(0, max(n1, 1), n2)
    pos2 = (
        pos1[source] + shift + rng.normal(0, noise, (n2, 2))
        if n1
        else rng.uniform([0, 0], [width, height], (n2, 2))
    )
    pos2 = np.clip(pos2, [0, 0], [width - 1, height - 1])

    extra1 = rng.normal(0, 0.3, (n1, extra_columns))
    if attribute_noise is None or n1 == 0:
        extra2 = rng.normal(0, 0.3, (n2, extra_columns))
    else:
        extra2 = extra1[source] + rng.normal(0, attribute_noise, (n2, extra_columns))
    return (
        pos1,
        np.hstack([pos1 / coordinate_scale, extra1]),
        pos2,
        np.hstack([pos2 / coordinate_scale, extra2]),
        source,
    )


def assert_dac_result_valid(result, n1: int, n2: int) -> None:
    """What every :class:`dac_ros.dac.DacResult` of an n1 x n2 run satisfies: shapes, index
    ranges, uniqueness, states that agree with the matches and the occlusion maps.
    """
    assert result.matches.shape[1:] == (2,) and result.matches.dtype == np.int64
    assert result.occluded1.shape == (n1,) and result.occluded2.shape == (n2,)
    assert result.state1.shape == (n1,) and result.state2.shape == (n2,)
    i, j = result.matches[:, 0], result.matches[:, 1]
    assert np.all((i >= 0) & (i < n1)) and np.all((j >= 0) & (j < n2))
    assert len(np.unique(i)) == len(i) and len(np.unique(j)) == len(j)
    assert np.all(result.state1[i] == j) and np.all(result.state2[j] == i)
    assert not result.occluded1[i].any() and not result.occluded2[j].any()
    assert np.all(result.state1[result.occluded1] == -1)
    assert np.all(result.state2[result.occluded2] == -1)
    assert np.all((result.state1 >= -1) & (result.state1 < n2))
    assert np.all((result.state2 >= -1) & (result.state2 < n1))
    assert result.distances.shape == (len(i),) and np.all(np.isfinite(result.distances))
    if result.converged:
        assert len(i) == (~result.occluded1).sum() == (~result.occluded2).sum()
