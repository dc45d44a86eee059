"""A camera driving forward through a 3D scene, with exact motion and visibility.

    .venv/bin/python bench/forward.py [--frames 30]
    .venv/bin/python bench/forward.py --tuning [--set NAME=VALUE ...]

The commonest robot motion, which the homography sets of ``bench/quality.py`` cannot have:
parallax, features leaving the view, and surfaces hiding one another. The scene
(:mod:`dac_ros.forward_scene`, ray-cast): a corridor 4 x 3 m (floor, walls, ceiling and far
wall textured with scikit-image pictures) with three boxes at several depths; the camera
drives forward, sways and turns a little, and passes the nearer boxes. Five sequences of
640 x 480 frames: slow (0.07 m a frame), fast (2.2 times that), slow with a box crossing
the view on its own (0.06 m a frame sideways), slow with two large boxes moving on their
own (:data:`MOVERS`: one keeps its distance while it changes lanes, one crosses the other
way while it draws away; together a fifth to a quarter of the frame), and slow with two
boxes crossing the road (:data:`CROSSERS`: a car and a pedestrian, across the camera's path
in opposite directions, less textured than the movers). A box that keeps the camera's
distance moves in the image as a point at infinity does, which every fundamental matrix of
the camera's motion accepts (``x2 ~ K R K^-1 x1`` lies on the epipolar line of ``x1``): only
the crossers are a motion that a fundamental matrix must reject. No setting of the project
was chosen on these scenes (held out) since ``refine.edge_asymmetry`` 0.3; ``--tuning``
drives through other ones (:func:`tuning_sequences`), where that value was chosen.

Per consecutive pair, at 3 px against the truth (a match counts only if its point is
visible in the next frame): DAC as a stream (``FrameMatcher``, the defaults), DAC without
the track rescue's alignment (``pipeline.rescue_alignment: false``), DAC without the check
of each match against its neighbours (``refine.coherence_px: 0``), the alignment's
placements alone on the pair (no DAC) and checked as a KLT front end would check them
(``bench/checks.py``: a 9 x 9 NCC, a RANSAC homography, a RANSAC fundamental matrix) and
those the pipeline can place (inside SUSAN's 5 px mask border: what DAC is given), KLT
(GFTT 1000, 3-level LK, forward-backward) and ORB(1000) + BF cross-check; on the movers'
sequences also the matches whose frame-1 feature lies on a moving box. The occlusion maps
against the truth (not visible in the other frame: hidden behind a nearer surface or out of
view; a feature within 1 px of a visible surface point counts as visible,
:meth:`~dac_ros.forward_scene.ForwardSequence.truth`): precision and recall, the recall of
each kind and how often the two kinds are told apart, for the published maps of both frames
and for DAC's own map. Tracks: correct for >= 10 frames, DAC's track ids (from the same
stream) against a chained KLT (``bench/tracks.py``). What DAC adds in the stream: its
matches beside the placements the same stream's track rescue gave it
(``PairResult.placements``, which carry the stream's history, unlike a pair's own
alignment), alone and through the same three checks, with the share of their correct
matches DAC keeps.
"""

from __future__ import annotations

import argparse
import time

import cv2
import numpy as np
from skimage import data

from dac_ros.config import pipeline_config
from dac_ros.forward_scene import (
    HIDDEN,
    OUT_OF_VIEW,
    VISIBLE,
    box,
    corridor,
    make_forward_sequence,
)
from dac_ros.pipeline import FrameMatcher
from dac_ros.visibility import OUT_OF_VIEW as OUT_OF_VIEW_STATE

from checks import CHECKS, FUNDAMENTAL_PX, alignment_method
from quality import klt_method, orb_method
from tracks import LONG, add_pair_to_tracks, klt_tracks, score

#: Forward speed of the slow sequences, m per frame; the fast one drives 2.2 times as fast.
SLOW = 0.07
FAST = 2.2 * SLOW
#: The crossing box's sideways speed, m per frame.
CROSSING = 0.06
#: The boxes that move on their own in the movers' sequence: (lo, hi) m at frame 0, texture,
#: velocity m per frame. The first drives ahead at the camera's slow speed while it changes
#: lanes to the right; the second crosses to the left while it draws away.
MOVERS = (
    ((-1.5, 0.3, 4.5), (-0.3, 1.5, 5.3), "coins", (0.03, 0.0, SLOW)),
    ((0.4, -0.6, 3.9), (1.5, 0.5, 4.4), "gravel", (-0.04, 0.0, 0.05)),
)
#: The boxes that cross the road in the crossers' sequence, as MOVERS: a car from the left
#: (3 m/s at 30 frames/s) beyond the rocket's box, a pedestrian from the right (1.8 m/s).
CROSSERS = (
    ((-2.2, -0.3, 7.0), (-0.6, 1.5, 8.0), "chelsea", (0.10, 0.0, 0.0)),
    ((0.6, -0.5, 4.6), (1.4, 1.5, 5.0), "coffee", (-0.06, 0.0, 0.0)),
)


def textures() -> dict[str, np.ndarray]:
    def gray(image):
        return cv2.cvtColor(image, cv2.COLOR_RGB2GRAY) if image.ndim == 3 else image

    names = ("grass", "brick", "chelsea", "moon", "coffee", "astronaut", "rocket", "camera")
    names += ("coins", "gravel")
    return {name: gray(getattr(data, name)()) for name in names}


def scene(crossing: bool = False, movers: bool = False, crossers: bool = False):
    """The corridor with its boxes (a box crossing the view from the left with ``crossing``;
    the two :data:`MOVERS` with ``movers``; the two :data:`CROSSERS` with ``crossers``).
    """
    tex = textures()
    rectangles = corridor(tex["grass"], tex["brick"], tex["chelsea"], tex["moon"], tex["coffee"])
    rectangles += box((-1.9, 0.4, 2.8), (-0.9, 1.5, 3.6), tex["astronaut"])
    rectangles += box((0.7, -0.3, 5.0), (1.8, 1.5, 6.2), tex["rocket"])
    rectangles += box((-0.6, 0.2, 11.0), (0.6, 1.5, 12.0), tex["camera"])
    if crossing:
        rectangles += box(
            (-2.6, -0.2, 6.0), (-1.9, 0.6, 6.6), tex["coffee"], velocity=(CROSSING, 0.0, 0.0)
        )
    for wanted, boxes in ((movers, MOVERS), (crossers, CROSSERS)):
        for lo, hi, texture, velocity in boxes if wanted else ():
            rectangles += box(lo, hi, tex[texture], velocity=velocity)
    return rectangles


def sequences(n_frames: int):
    return {
        f"slow ({SLOW} m/frame)": make_forward_sequence(scene(), n_frames, speed=SLOW, seed=1),
        f"fast ({FAST:.3f} m/frame)": make_forward_sequence(scene(), n_frames, speed=FAST, seed=2),
        "slow, a box crossing": make_forward_sequence(
            scene(crossing=True), n_frames, speed=SLOW, seed=3
        ),
        MOVERS_SEQUENCE: make_forward_sequence(scene(movers=True), n_frames, speed=SLOW, seed=4),
        CROSSERS_SEQUENCE: make_forward_sequence(
            scene(crossers=True), n_frames, speed=SLOW, seed=5
        ),
    }


def tuning_sequences(n_frames: int):
    """Drives to tune on, apart from :func:`sequences`' (no figure of docs/benchmarks.md
    comes from them): other textures on the corridor and three other boxes, a static drive
    that turns more, and one that sways more past two boxes moving on their own (one
    crosses to the left as it draws away, one crosses to the right).
    """
    tex = textures()
    rectangles = corridor(tex["brick"], tex["coins"], tex["gravel"], tex["camera"], tex["grass"])
    rectangles += box((1.0, 0.2, 3.4), (1.8, 1.5, 4.2), tex["moon"])
    rectangles += box((-1.6, -0.4, 6.0), (-0.5, 1.5, 7.0), tex["coffee"])
    rectangles += box((0.2, 0.5, 9.0), (1.2, 1.5, 10.0), tex["chelsea"])
    movers = box((-0.2, 0.1, 5.0), (0.9, 1.5, 5.8), tex["astronaut"], velocity=(-0.05, 0.0, 0.02))
    movers += box((-1.8, -0.5, 4.2), (-0.9, 0.6, 4.8), tex["rocket"], velocity=(0.07, 0.0, 0.0))
    return {
        "tuning: static, turning": make_forward_sequence(
            rectangles, n_frames, speed=0.08, seed=11, yaw_deg=6.0
        ),
        "tuning: two boxes moving": make_forward_sequence(
            rectangles + movers, n_frames, speed=0.06, seed=12, sway=0.25
        ),
    }


def tuning_main(n_frames: int, settings: dict) -> None:
    """DAC (defaults and ``settings``) on :func:`tuning_sequences`: correct per pair @ P@3,
    over the whole frame and on the moving boxes.
    """
    print(f"settings: {settings or 'defaults'}")
    for name, sequence in tuning_sequences(n_frames).items():
        rows = dac_stream(sequence, settings)[0]
        whole, movers = summary(rows), summary(rows, movers=True)
        print(
            f"{name}: {whole[0]:.1f} @ {whole[1]:.4f}, on the movers "
            f"{movers[0]:.1f} @ {movers[1]:.4f}",
            flush=True,
        )


#: The sequences whose matches on the moving boxes are reported apart.
MOVERS_SEQUENCE = "slow, two boxes moving"
CROSSERS_SEQUENCE = "slow, two boxes crossing the road"


def on_movers(sequence, t, points):
    """(N,) bool: ``points`` (N, 2) of frame t lie on a rectangle that moves on its own."""
    _, which = sequence.cast(t, points)
    moving = np.array([any(r.velocity) for r in sequence.rectangles] + [False])
    return moving[which]


def movers_share(sequence) -> float:
    """The mean share of the frame that the moving rectangles cover."""
    width, height = sequence.size
    grid = np.mgrid[2:width:4, 2:height:4].reshape(2, -1).T.astype(float)
    return float(
        np.mean([on_movers(sequence, t, grid).mean() for t in range(len(sequence.frames))])
    )


def pair_figures(sequence, t, p1, p2, matches):
    """(correct, matched, correct on the movers, matched on the movers, and the wrong ones by
    kind: at a depth edge, hidden, out of view, and of those at a depth edge the ones that
    moved as the surface beside) at 3 px for ``matches`` of frame t (on the movers: frame t's
    feature lies on a moving rectangle; kinds: :func:`wrong_kinds`).
    """
    if not len(matches):
        return (0,) * FIGURES
    first, second = p1[matches[:, 0]], p2[matches[:, 1]]
    correct = sequence.correct(t, first, second)
    moving = on_movers(sequence, t, first)
    edge, hidden, out, beside = wrong_kinds(sequence, t, first[~correct], second[~correct])
    return (
        int(correct.sum()),
        len(matches),
        int(correct[moving].sum()),
        int(moving.sum()),
        int(edge.sum()),
        int(hidden.sum()),
        int(out.sum()),
        int(beside.sum()),
    )


#: The numbers :func:`pair_figures` gives per pair.
FIGURES = 8


KLT_LABEL = "KLT (GFTT 1000 + LK, fwd-bwd)"
#: A wrong match is "at a depth edge" where another surface, nearer or farther by 10 % of the
#: depth, lies this close to its frame-1 feature (px).
DEPTH_EDGE_PX = 4


def wrong_kinds(sequence, t, first, second):
    """What wrong matches ``first`` (frame t) -> ``second`` (frame t + 1), (M, 2) px each, are,
    as (M,) bool each, one kind a match: ``edge``, another surface (nearer or farther by 10 %)
    within :data:`DEPTH_EDGE_PX` px of the feature: a T-junction, the corner a nearer
    surface's outline makes with the texture behind it, which slides along the outline as
    the two surfaces move apart, or a feature whose window straddles both surfaces; else
    ``hidden`` (behind a nearer surface in frame t + 1) or ``out`` (out of view). And
    ``beside`` (a part of ``edge``): the match lies within 3 px of where a visible point of
    the other surface within :data:`DEPTH_EDGE_PX` px moves, its motion applied at the
    feature: a silhouette's corner whose position falls a pixel or two across the outline,
    which the truth gives the surface under it (:data:`~dac_ros.forward_scene.EDGE_PX`).
    """
    codes = sequence.visibility(t, first)
    depth, _ = sequence.cast(t, first)
    edge = np.zeros(len(first), bool)
    beside = np.zeros(len(first), bool)
    for radius in range(1, DEPTH_EDGE_PX + 1):
        angles = np.linspace(0, 2 * np.pi, 8 * radius, endpoint=False)
        offsets = radius * np.column_stack([np.cos(angles), np.sin(angles)])
        around = first[:, None, :] + offsets[None]
        near_depth, _ = sequence.cast(t, around.reshape(-1, 2))
        ratio = near_depth.reshape(len(first), len(offsets)) / depth[:, None]
        other = (ratio < 0.9) | (ratio > 1 / 0.9)
        edge |= other.any(axis=1)
        rows, columns = np.nonzero(other & ~beside[:, None])
        if len(rows):
            points = around[rows, columns]
            moved, moved_codes = sequence.truth(t, points)
            carried = first[rows] + (moved - points)
            near = np.linalg.norm(carried - second[rows], axis=1) <= 3.0
            beside[rows[near & (moved_codes == VISIBLE)]] = True
    return edge, (codes == HIDDEN) & ~edge, (codes == OUT_OF_VIEW) & ~edge, beside


#: The placements the track rescue keeps: inside SUSAN's mask border (5 px, full mode).
INSIDE_LABEL = "inside SUSAN's mask border"


def inside_mask_border_kept(g1, g2, p1, p2, matches):
    """The placements whose frame-2 end the pipeline can place (``Detector.inside``)."""
    if not len(matches):
        return matches
    return matches[pipeline_config().detector.inside(p2[matches[:, 1]], g2.shape)]


def occlusion_counts():
    """Occlusion figures of one frame's maps, summed over the pairs (:func:`add_occlusion`)."""
    return {"flagged": 0, "right": 0, "hidden": 0, "out": 0, "found": [0, 0], "kind": 0}


def add_occlusion(counts, flagged, out_flagged, codes):
    """Add one frame's map: ``flagged`` (N,) bool not visible by the method, ``out_flagged``
    (N,) bool of those said to be out of view (None: no kinds), ``codes`` (N,) the truth.
    """
    truly = codes != VISIBLE
    counts["flagged"] += int(flagged.sum())
    counts["right"] += int((flagged & truly).sum())
    counts["hidden"] += int((codes == HIDDEN).sum())
    counts["out"] += int((codes == OUT_OF_VIEW).sum())
    counts["found"][0] += int((flagged & (codes == HIDDEN)).sum())
    counts["found"][1] += int((flagged & (codes == OUT_OF_VIEW)).sum())
    if out_flagged is not None:
        both = flagged & truly
        counts["kind"] += int((out_flagged[both] == (codes[both] == OUT_OF_VIEW)).sum())


def dac_stream(sequence, settings=None, checks=None):
    """Per pair :func:`pair_figures`, occlusion figures summed over the pairs (the published
    maps of both frames, ``previous`` and ``current``: OCCLUDED or OUT_OF_VIEW; DAC's own
    map of frame 1, ``dac``: no winner inside the delta-sphere), the stream's tracks
    (``bench/tracks.py``'s {track id: [(frame, x, y), ...]}) and, with ``checks`` ({label:
    check}, ``bench/checks.py``), the stream's own placements (``PairResult.placements``:
    what its track rescue gave DAC) as matches, alone ({""}) and through each check: {label:
    rows}.
    """
    matcher = FrameMatcher(pipeline_config(settings))
    rows: list = []
    tracks: dict = {}
    occlusion = {"previous": occlusion_counts(), "current": occlusion_counts()}
    occlusion["dac"] = occlusion_counts()
    placed: dict = {"": [], **{label: [] for label in checks or {}}}
    for t, frame in enumerate(sequence.frames):
        result = matcher.process(frame, t * 33_333_333)
        if result is None:
            continue
        add_pair_to_tracks(tracks, t, result)
        p1, p2 = result.keypoints1, result.keypoints2
        rows.append(pair_figures(sequence, t - 1, p1, p2, result.matches))
        if checks is not None:
            placed[""].append(pair_figures(sequence, t - 1, p1, p2, result.placements))
            for label, check in checks.items():
                kept = check(sequence.frames[t - 1], frame, p1, p2, result.placements)
                placed[label].append(pair_figures(sequence, t - 1, p1, p2, kept))
        codes1 = sequence.visibility(t - 1, result.keypoints1)
        codes2 = sequence.visibility(t, result.keypoints2, t - 1)
        add_occlusion(occlusion["dac"], result.dac.occluded1, None, codes1)
        for key, flagged, states, codes in (
            ("previous", result.not_visible1, result.states1, codes1),
            ("current", result.not_visible2, result.states2, codes2),
        ):
            add_occlusion(occlusion[key], flagged, states == OUT_OF_VIEW_STATE, codes)
    return rows, occlusion, tracks, placed


def per_pair(sequence, method, checks=None):
    """Per pair :func:`pair_figures` of ``method``'s matches: {""}: rows, and with ``checks``
    ({label: check}, ``bench/checks.py``) also {label: rows} of the matches each check keeps.
    """
    rows: dict = {"": [], **{label: [] for label in checks or {}}}
    for t in range(len(sequence.frames) - 1):
        g1, g2 = sequence.frames[t], sequence.frames[t + 1]
        p1, p2, matches, _, _ = method(g1, g2)
        rows[""].append(pair_figures(sequence, t, p1, p2, matches))
        for label, check in (checks or {}).items():
            rows[label].append(pair_figures(sequence, t, p1, p2, check(g1, g2, p1, p2, matches)))
    return rows


def summary(rows, movers=False):
    """(mean correct per pair, P@3) over ``rows`` (of :func:`pair_figures`; on the movers
    with ``movers``).
    """
    table = np.array(rows, float).reshape(-1, FIGURES)
    correct, matched = (table[:, 2], table[:, 3]) if movers else (table[:, 0], table[:, 1])
    return correct.mean(), correct.sum() / max(matched.sum(), 1)


#: The stream's own placements: what the track rescue of DAC's stream gave DAC, pair by pair.
STREAM_PLACEMENTS = "the stream's placements (no DAC)"


def wrong_summary(rows):
    """Per pair: (wrong, at a depth edge, hidden, out of view, at a depth edge and moved as
    the surface beside) of ``rows`` (:func:`pair_figures`).
    """
    table = np.array(rows, float).reshape(-1, FIGURES)
    return (table[:, 1] - table[:, 0]).mean(), *table[:, 4:8].mean(axis=0)


def wrong_table(results, labels) -> None:
    """What the wrong matches are, per sequence (``results``: {sequence: {label: rows}})."""
    print(
        "\nThe wrong matches (> 3 px from the truth, or of a feature not visible in frame 2) "
        "by kind, per pair: at a depth edge (another surface, nearer or farther by 10 %, within "
        f"{DEPTH_EDGE_PX} px of the feature: T-junctions, which slide along a nearer "
        "surface's outline, and windows on two surfaces; of them, moved as the surface beside: "
        "within 3 px of where a visible point of the other surface that close moves, a "
        "silhouette's corner a pixel or two across the outline, which the truth gives the "
        "surface under it), else hidden or out of view in frame 2, the rest on the feature's "
        "own surface, away from any depth edge:\n"
    )
    print(
        "| sequence | method | wrong | at a depth edge | of them, moved as the surface beside "
        "| hidden | out of view | the rest |"
    )
    print("|---|---|---|---|---|---|---|---|")
    for name, by_label in results.items():
        for label in labels:
            wrong, edge, hidden, out, beside = wrong_summary(by_label[label])
            rest = wrong - edge - hidden - out
            print(
                f"| {name} | {label} | {wrong:.1f} | {edge:.1f} | {beside:.1f} | {hidden:.1f} "
                f"| {out:.1f} | {rest:.1f} |"
            )


def stream_table(stream_rows) -> None:
    """What DAC adds in the stream: its matches against the placements it was given (the
    same stream's, ``PairResult.placements``) alone and through each check, correct per
    pair @ P@3 over the whole frame and on the moving boxes, and the share of the
    placements' correct matches DAC keeps.
    """
    print(
        "\nWhat DAC adds in the stream: its matches against the placements the same stream's "
        "track rescue gave it (`PairResult.placements`), alone and through each check "
        "(+: the placements that pass the check; the table above checks a pair's own "
        "alignment, which has no history: its placements are other ones). Correct per pair @ "
        "P@3; on the moving boxes where there are any; kept: DAC's correct count as a share "
        "of the placements'.\n"
    )
    labels = list(next(iter(stream_rows.values())))
    fundamental = f"+ RANSAC F ({FUNDAMENTAL_PX:g} px)"
    on_movers = [labels[0], STREAM_PLACEMENTS, fundamental]
    print(
        "| sequence | "
        + " | ".join(labels)
        + " | kept | on the movers: "
        + " | ".join(on_movers)
        + " | DAC / RANSAC F on the movers |"
    )
    print("|---|" + "---|" * (len(labels) + 5))
    for name, rows in stream_rows.items():
        whole = [summary(rows[label]) for label in labels]
        cells = [f"{c:.0f} @ {p:.3f}" for c, p in whole]
        cells.append(f"{whole[0][0] / max(whole[1][0], 1e-9):.1%}")
        if name in (MOVERS_SEQUENCE, CROSSERS_SEQUENCE):
            movers = {label: summary(rows[label], movers=True) for label in labels}
            cells += [f"{c:.1f} @ {p:.3f}" for c, p in (movers[x] for x in on_movers)]
            cells.append(f"{movers[labels[0]][0] / max(movers[fundamental][0], 1e-9):.2f}")
        else:
            cells += ["-"] * 4
        print(f"| {name} | " + " | ".join(cells) + " |")


def main(argv=None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--frames", type=int, default=30)
    parser.add_argument("--tuning", action="store_true", help="DAC on the tuning drives only")
    parser.add_argument(
        "--set", action="append", default=[], metavar="NAME=VALUE", help="with --tuning"
    )
    args = parser.parse_args(argv)
    cv2.setNumThreads(1)
    if args.tuning:
        import yaml

        settings = {name: yaml.safe_load(v) for name, v in (i.split("=", 1) for i in args.set)}
        tuning_main(args.frames, settings)
        return 0
    started = time.perf_counter()
    made = sequences(args.frames)
    print(
        f"# A camera driving forward through a 3D scene ({args.frames} frames of 640x480 each; "
        f"rendered in {time.perf_counter() - started:.0f} s; held-out scenes)\n"
    )
    placements = "alignment's placements alone (pair, no DAC)"
    inside_label = f"placements {INSIDE_LABEL}"
    checks = {**CHECKS, INSIDE_LABEL: inside_mask_border_kept}
    methods = {
        "DAC (defaults, stream)": {},
        "DAC without the alignment": {"pipeline.rescue_alignment": False},
        "DAC without the coherence check": {"refine.coherence_px": 0.0},
        placements: alignment_method,
        **{f"placements {label}": None for label in checks},
        KLT_LABEL: klt_method,
        "ORB(1000) + BF cross-check": orb_method,
    }
    print(
        "Correct matches per pair @ P@3. The placements' checks (`bench/checks.py`) keep the "
        "placements that pass a KLT front end's standard check; "
        f'"{inside_label}": those the pipeline can place and describe, the rest lands '
        "within SUSAN's mask border of the frame's edge.\n"
    )
    print("| sequence | median flow px | " + " | ".join(methods) + " |")
    print("|---|---|" + "---|" * len(methods))
    occlusions, track_rows, mover_rows, stream_rows, wrong_rows = {}, {}, {}, {}, {}
    for name, sequence in made.items():
        flows = []
        for t in range(len(sequence.frames) - 1):
            grid = np.mgrid[20:620:40, 20:460:40].reshape(2, -1).T.astype(float)
            moved, codes = sequence.truth(t, grid)
            flows += np.linalg.norm(moved - grid, axis=1)[codes == 0].tolist()
        results = {}
        for label, method in methods.items():
            if isinstance(method, dict):
                results[label], occlusion, tracks, placed = dac_stream(
                    sequence, method, None if method else CHECKS
                )
                if not method:
                    occlusions[name] = occlusion
                    dac_long = score(sequence, tracks)[0]
                    stream_rows[name] = {label: results[label]} | {
                        check or STREAM_PLACEMENTS: rows for check, rows in placed.items()
                    }
            elif method is alignment_method:
                checked = per_pair(sequence, method, checks)
                results[label] = checked.pop("")
                results.update({f"placements {check}": rows for check, rows in checked.items()})
            elif method is not None:
                results[label] = per_pair(sequence, method)[""]
        cells = ["{:.0f} @ {:.3f}".format(*summary(results[label])) for label in methods]
        print(f"| {name} | {np.median(flows):.1f} | " + " | ".join(cells) + " |", flush=True)
        if name in (MOVERS_SEQUENCE, CROSSERS_SEQUENCE):
            mover_rows[name] = (movers_share(sequence), results)
        wrong_rows[name] = results | {STREAM_PLACEMENTS: stream_rows[name][STREAM_PLACEMENTS]}
        klt_long = score(sequence, klt_tracks(sequence.frames)[0])[0]
        track_rows[name] = (dac_long, klt_long)
    fundamental = f"placements + RANSAC F ({FUNDAMENTAL_PX:g} px)"
    print(
        "\nMatches on the moving boxes (their frame-1 feature lies on a box that moves on its "
        "own; share: of the frame the boxes cover on average), correct per pair @ P@3, and "
        "DAC's correct count on them as a multiple of the fundamental-matrix RANSAC's:\n"
    )
    print("| sequence | share | " + " | ".join(methods) + " | DAC / RANSAC F |")
    print("|---|---|" + "---|" * (len(methods) + 1))
    for name, (share, results) in mover_rows.items():
        cells = ["{:.1f} @ {:.3f}".format(*summary(results[m], movers=True)) for m in methods]
        ratio = summary(results[next(iter(methods))], movers=True)[0] / max(
            summary(results[fundamental], movers=True)[0], 1e-9
        )
        print(f"| {name} | {share:.0%} | " + " | ".join(cells) + f" | {ratio:.2f} |")
    stream_table(stream_rows)
    wrong_table(wrong_rows, [next(iter(methods)), STREAM_PLACEMENTS, KLT_LABEL])
    print(f"\nTracks correct for >= {LONG} frames:\n")
    print("| sequence | DAC | chained KLT | DAC / KLT |")
    print("|---|---|---|---|")
    for name, (dac_long, klt_long) in track_rows.items():
        print(f"| {name} | {dac_long} | {klt_long} | {dac_long / max(klt_long, 1):.2f} |")
    print(
        "\nOcclusion maps against the truth (not visible in the other frame: hidden behind a "
        "nearer surface, or out of view), summed over the pairs. Published: OCCLUDED or "
        "OUT_OF_VIEW in OcclusionMaps; kinds told apart: of the features rightly flagged, "
        "those whose state (OCCLUDED / OUT_OF_VIEW) is their truth (hidden / out of view). "
        "DAC alone: its own map (no winner inside the delta-sphere), frame 1.\n"
    )
    print(
        "| sequence | map | flagged | precision | recall | recall: hidden (truth) | "
        "recall: out of view (truth) | kinds told apart |"
    )
    print("|---|---|---|---|---|---|---|---|")
    labels = {
        "previous": "published, frame 1",
        "current": "published, frame 2",
        "dac": "DAC alone, frame 1",
    }
    for name, maps in occlusions.items():
        for key, label in labels.items():
            o = maps[key]
            truth = o["hidden"] + o["out"]
            kinds = f"{o['kind'] / max(o['right'], 1):.3f}" if key != "dac" else "-"
            print(
                f"| {name} | {label} | {o['flagged']} | {o['right'] / max(o['flagged'], 1):.3f} | "
                f"{o['right'] / max(truth, 1):.3f} | {o['found'][0] / max(o['hidden'], 1):.3f} "
                f"({o['hidden']}) | {o['found'][1] / max(o['out'], 1):.3f} ({o['out']}) | "
                f"{kinds} |"
            )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
