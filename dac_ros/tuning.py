"""The tuned numbers of the track rescue's alignment and of the parallax check, as settings
(``rescue.*``, ``parallax.*`` in :mod:`dac_ros.settings`).

They are measured choices, not constants of the method: docs/design.md says on which
benchmarks and scenes each was chosen, and what the alternatives gave. This module imports
nothing of the package, so the settings table, the configs and the modules that use them
can all import it.
"""

from __future__ import annotations

from dataclasses import dataclass, fields


@dataclass(frozen=True)
class RescueConfig:
    """The track rescue's alignment (:func:`~dac_ros.tracks.aligned_rescue`): pyramidal
    Lucas-Kanade of each feature's neighbourhood from where it is expected.

    Attributes
    ----------
    window, retry_window, levels : int, int, int
        Window side, px, where a motion is predicted (the stream's, the gyro's); where the
        first prediction did not find a feature and the next one (or a motion found) is
        tried; pyramid levels above the frame for both (each halves it: motions up to about
        ``(window / 2) * 2**levels`` px from the prediction are found).
    search_window, search_levels : int, int
        The same where no motion is predicted (a first pair, a predicted motion that was
        wrong): KLT's usual 21 x 21 px.
    search_share : float
        The wide search runs only while more than this share of the features is still to be
        found (else a predicted motion found most, and a wide window for the rest passes
        wrong ones).
    search_probe : int
        ... on a sample of this many only: when their placements fit no homography, the coarse
        pass gives the motion instead; when they fit one, the rest start where it puts them
        (at full resolution where it only shifts a window), and only those not found there
        are searched from where they were.
    shift_corner_px : float
        ... at full resolution where that motion moves a ``search_window`` window's corners
        less than this from a shift (:func:`~dac_ros.tracks._only_shifts`); elsewhere in the
        frame warped back by it. 1.5 px (a turn of about 5.8 degrees) chosen on
        ``bench/quality.py``'s consecutive pairs (rotation up to 5 deg): 729 correct
        placements a pair, 680 with 1 px (3.9 degrees), the same with 2 and 3 px.
    retry_same_px : float
        Features no prediction found are aligned once more from where the homography the
        found ones agree on puts them, unless that start lies within this many px of one
        tried already.
    round_trip_px, check_levels : float, int
        A position counts when the alignment from it back to the previous frame (from the
        origin, with this many pyramid levels) lands within ``round_trip_px`` of the origin.
    spacing_px : float
        A placed feature closer than this to one placed before is dropped; a detection this
        close to a placed feature is the same corner.
    """

    window: int = 9
    retry_window: int = 13
    levels: int = 3
    search_window: int = 21
    search_levels: int = 3
    search_share: float = 0.5
    search_probe: int = 200
    shift_corner_px: float = 1.5
    retry_same_px: float = 1.0
    round_trip_px: float = 0.3
    check_levels: int = 0
    spacing_px: float = 2.0

    def __post_init__(self) -> None:
        _check_positive(self, "window", "retry_window", "search_window", "search_probe")
        if not 0 <= self.search_share <= 1:
            raise ValueError(f"search_share must be in [0, 1], got {self.search_share!r}")

    @property
    def predicted(self) -> dict[str, int]:
        """The alignment's window and levels from a predicted motion."""
        return {"window": self.window, "levels": self.levels}

    @property
    def retried(self) -> dict[str, int]:
        """... from the next prediction, or a motion found."""
        return {"window": self.retry_window, "levels": self.levels}

    @property
    def searched(self) -> dict[str, int]:
        """... where nothing predicted the motion."""
        return {"window": self.search_window, "levels": self.search_levels}


@dataclass(frozen=True)
class ParallaxConfig:
    """The parallax check and correction (:mod:`dac_ros.parallax`).

    Attributes
    ----------
    off_model_px : float
        A placement is off the homography beyond this residual, px ...
    agree_px : float
        ... and coherent when its residual lies this close to its neighbours' median, px; a
        match agrees with the local motion within this of the neighbours' median motion.
    affine_agree_px : float
        A match the median misses agrees within this distance of its nearest placements'
        affine motion, px: tighter than ``agree_px``, since a fit of six numbers to a dozen
        placements follows a wrong match more readily than a median does.
    ambiguous_ncc : float
        An off-model placement is ambiguous (a repeated structure) when frame 2 correlates
        this well (NCC) between its neighbourhood and the one where the homography puts its
        origin.
    min_coherent, min_share : int, float
        The correction is made with at least this many coherent placements off the
        homography, at least this share of all placements.
    """

    off_model_px: float = 4.0
    agree_px: float = 1.5
    affine_agree_px: float = 0.7
    ambiguous_ncc: float = 0.5
    min_coherent: int = 50
    min_share: float = 0.15

    def __post_init__(self) -> None:
        _check_positive(self, "off_model_px", "agree_px", "affine_agree_px")
        if not 0 <= self.min_share <= 1 or self.min_coherent < 0:
            raise ValueError(
                f"min_coherent must be >= 0 and min_share in [0, 1], got "
                f"{self.min_coherent!r} and {self.min_share!r}"
            )


def _check_positive(config: RescueConfig | ParallaxConfig, *names: str) -> None:
    """ValueError naming the first of ``names`` whose value in ``config`` is not > 0, or any
    field that is negative.
    """
    for name in names:
        if not getattr(config, name) > 0:
            raise ValueError(f"{name} must be > 0, got {getattr(config, name)!r}")
    for field in fields(config):
        if getattr(config, field.name) < 0:
            raise ValueError(f"{field.name} must be >= 0, got {getattr(config, field.name)!r}")
