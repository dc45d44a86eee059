"""The Double Asynchronous Competitor (DAC): two coupled self-organising maps for matching.

G. Cirrincione and M. Cirrincione, "Neural Networks for Matching in Computer Vision",
KES/WIRN 2007, LNAI 4692, pp. 688-695 (sec. 2 for the network, sec. 3 for the schedules).

Two SOFMs are built on the features of two images (positions in pixels, x = column, y = row;
attribute vectors of any dimension d):

* **NN12** has image 1's features as neurons: lattice positions ``pos1``, weights initialised
  to ``attr1``; its training set is image 2's vectors ``attr2``.
* **NN21** is the reverse: lattice ``pos2``, weights ``attr2``, training set ``attr1``.

A presented input x finds the nearest active neuron; it *wins* only if its weight lies in the
hypersphere of radius delta(t) around x (otherwise the input has no winner). The winner and its
Gaussian lattice neighbourhood ``G = exp(-|r_i - r_win|^2 / (2 rho(t)^2))`` learn
(eq. 1: ``w_i <- w_i + alpha(t) G (x - w_i)``). The coupling (sec. 2, steps 1-5): when input k
of image 2 wins neuron f of NN12, then in NN21 neuron k learns from input vector f (with its
neighbourhood) if its weight lies in the delta-sphere around f; symmetrically for NN21.

One DAC epoch = an NN21 half epoch (all of image 1's training set) then an NN12 half epoch
(all of image 2's). After each half epoch the inputs without a winner are *occluded*: their
state is set to "none", they leave the training set, and their twin neuron (the same feature
in the other map) is inactivated. Otherwise the state holds the winner's index. After each
epoch the stop criterion checks that every non-occluded feature's match is confirmed by the
other map (``state2[state1[i]] == i``); DAC stops when all are.

Readings of what the paper leaves open are selectable in :class:`DacConfig` (see there); the
defaults are the pipeline's.

Cost: a presentation visits O(neighbourhood) neurons, not O(N): the winner search is gated by
a grid on the coordinate columns (exact), the neighbourhood update by a grid on the lattice
(exact), and broad neighbourhoods move their neurons through a sampled displacement field
(bounded error, ``DacConfig.neighbourhood_field``); see :mod:`dac_ros.kernels.som`.
:mod:`dac_ros.dac_reference` is the same algorithm in plain NumPy, which the kernels are
tested against.
"""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import Any, Literal, get_args

import numpy as np
from numpy.typing import ArrayLike

from .kernels import som
from .kernels.som_driver import MapStorage, Training, timed_half_epoch
from .kernels.som_state import LearningRule, Schedules

__all__ = [
    "NEIGHBOURHOODS",
    "SCHEDULES",
    "TIME_UNITS",
    "UPDATES",
    "DacConfig",
    "DacResult",
    "delta_heuristic",
    "match",
    "neighbourhood_gain",
    "schedule_value",
]

# The readings of what the paper leaves open (see DacConfig).
Schedule = Literal["inverse", "constant"]
TimeUnit = Literal["epoch", "presentation"]
Neighbourhood = Literal["lattice", "weights"]
Update = Literal["kohonen", "displacement"]
#: Why DAC stopped (:attr:`DacResult.stop_reason`).
StopReason = Literal["converged", "stalled", "max_epochs", "deadline", "cancelled", "empty"]
SCHEDULES: tuple[Schedule, ...] = get_args(Schedule)
TIME_UNITS: tuple[TimeUnit, ...] = get_args(TimeUnit)
NEIGHBOURHOODS: tuple[Neighbourhood, ...] = get_args(Neighbourhood)
UPDATES: tuple[Update, ...] = get_args(Update)


@dataclass(frozen=True)
class DacConfig:
    """DAC parameters (units: alpha dimensionless; rho in lattice units, i.e. pixels; delta in
    attribute-space units).

    The defaults are the pipeline's (tuned on ``bench/quality.py``'s consecutive real frames,
    for attribute vectors normalised by :func:`dac_ros.attributes.normalise_pair`);
    :meth:`paper` gives the paper's own schedules (sec. 3). ``schedule``, ``time_unit``,
    ``neighbourhood`` and ``update`` are the *readings* of what the paper leaves open: they
    exist to reproduce Table 1 (``bench/table1.py``) and are not offered as node parameters.

    Attributes
    ----------
    alpha, rho, delta : (float, float)
        Initial and final values of the learning rate, the Gaussian neighbourhood's standard
        deviation and the winner-acceptance radius. ``delta=None`` uses
        :func:`delta_heuristic` (a constant, as the paper's heuristic suggests).
    schedule : {"inverse", "constant"}
        "inverse": ``v(t) = max(v0 / t, v1)`` -- "inversely proportional to the iteration number
        ... after reaching the minimum, the function remains constant" (sec. 3).
        "constant": ``v(t) = v0``.
    time_unit : {"epoch", "presentation"}
        What the paper's "iteration number" t counts: DAC epochs (t = 1 in the first epoch),
        or single input presentations across both maps (t = 1, 2, ...).
    neighbourhood : {"lattice", "weights"}
        Distance inside eq. (2): between lattice positions ``r_i - r_win`` (the usual SOFM
        reading, and the paper's "grid distance around the winning neuron"), or between
        weight vectors ``w_i - w_win`` (the OCR'd equation's literal text).
    update : {"kohonen", "displacement"}
        "kohonen": eq. (1) as printed, ``w_i += alpha G (x - w_i)``.
        "displacement": neighbours follow the winner's correction,
        ``w_i += alpha G (x - w_win)``; the winner itself is unchanged from eq. (1). This is
        the "continuity constraint" the paper attributes to the neighbourhood, without the
        collapse of the whole map onto the latest input that eq. (1) causes when the
        neighbourhood covers the image.
    max_epochs : int
        Stop there if the criterion is not met (``converged=False``).
    delta_factor : float
        k in ``delta = k * (mean(D) - std(D))`` for the heuristic (paper: 1.1 to 1.2).
    seed : int
        Seeds the presentation order (a fresh permutation per half epoch).
    spatial_columns : tuple of int, optional
        Columns that the neighbourhood update moves (the winner always learns in every
        column). None: all columns, as in the paper's synthetic experiment where the
        attributes are the coordinates. With image attributes the pipeline passes the
        coordinate columns: neighbours then follow the winner's displacement in the image
        (continuity), while their photometric attributes stay theirs.
    stop_when_stalled : bool
        Not in the paper: once delta is at its floor, an epoch that changes no state
        variable ends the run (``stop_reason="stalled"``, not converged). The acceptance
        decisions are then fixed; the remaining epochs would only nudge the weights.
    neighbourhood_field : bool
        Speed, not the paper: with the displacement update on the lattice and t counting
        epochs, a broad neighbourhood (whose 4-rho disc holds more than about 30 neurons)
        moves its neurons through a displacement field sampled every rho / 2
        and interpolated (Catmull-Rom): each neighbour's move is within 1.2 % of
        ``alpha |step|`` of eq. (1)'s, the winner's is exact. False: every move exact. Winner
        search and narrow neighbourhoods are exact either way.
    """

    alpha: tuple[float, float] = (0.1, 0.01)
    rho: tuple[float, float] = (150.0, 10.0)
    delta: tuple[float, float] | None = (1.0, 0.25)
    schedule: Schedule = "inverse"
    time_unit: TimeUnit = "epoch"
    neighbourhood: Neighbourhood = "lattice"
    update: Update = "displacement"
    max_epochs: int = 10
    delta_factor: float = 1.15
    seed: int = 0
    stop_when_stalled: bool = True
    spatial_columns: tuple[int, ...] | None = None
    neighbourhood_field: bool = True

    @classmethod
    def paper(cls, **changes: Any) -> DacConfig:
        """The paper's settings (sec. 3): alpha 0.3 -> 0.03, rho 150 -> 3 px, delta from the
        heuristic, inverse schedules over epochs, eq. (1) as printed; ``changes`` override.
        """
        return cls(
            **{
                "alpha": (0.3, 0.03),
                "rho": (150.0, 3.0),
                "delta": None,
                "update": "kohonen",
                **changes,
            }
        )

    def __post_init__(self) -> None:
        for name, allowed in (
            ("schedule", SCHEDULES),
            ("time_unit", TIME_UNITS),
            ("neighbourhood", NEIGHBOURHOODS),
            ("update", UPDATES),
        ):
            if getattr(self, name) not in allowed:
                raise ValueError(f"{name} must be one of {allowed}, got {getattr(self, name)!r}")
        for name in ("alpha", "rho", "delta"):
            value = getattr(self, name)
            if value is None and name == "delta":
                continue
            if len(value) != 2 or not all(np.isfinite(v) and v > 0 for v in value):
                raise ValueError(f"{name} must be two positive finite numbers, got {value!r}")
        if not 0 < self.alpha[0] <= 1 or not 0 < self.alpha[1] <= 1:
            raise ValueError(f"alpha values must lie in (0, 1], got {self.alpha!r}")
        if self.spatial_columns is not None and any(int(c) < 0 for c in self.spatial_columns):
            raise ValueError(
                f"spatial_columns must be column indices, got {self.spatial_columns!r}"
            )
        if int(self.max_epochs) < 1:
            raise ValueError(f"max_epochs must be >= 1, got {self.max_epochs!r}")
        if not self.delta_factor > 0:
            raise ValueError(f"delta_factor must be > 0, got {self.delta_factor!r}")


@dataclass(frozen=True)
class DacResult:
    """Outcome of one DAC run.

    Attributes
    ----------
    matches : (M, 2) int64
        Accepted matches ``(i, j)``: feature i of image 1 with feature j of image 2, sorted by
        i; each i and each j appears at most once.
    occluded1, occluded2 : (N1,), (N2,) bool
        The occlusion maps: features that found no winner inside the delta-sphere.
    state1, state2 : (N1,), (N2,) int64
        The state variables: index of the winner in the other image, -1 if occluded.
    distances : (M,) float64
        ``|attr1[i] - attr2[j]|`` of each match (attribute-space units).
    epochs : int
    converged : bool
        True when every non-occluded feature of both images is in a confirmed match.
    stop_reason : str
        "converged"; "stalled" (an epoch changed no state variable, so later epochs with
        the floored schedules would not either: DAC stops early, not converged);
        "max_epochs"; "deadline" (stopped at ``match``'s deadline, within a half epoch: the
        result is that of the presentations made, not converged); "cancelled" (the same, by
        ``match``'s ``cancel``); "empty" for empty inputs.
    delta : float
        Initial acceptance radius used (after the heuristic when ``delta=None``).
    weights1, weights2 : (N1, d), (N2, d) float64
        The final weights of NN12 (whose neurons are image 1's features) and of NN21.
    """

    matches: np.ndarray
    occluded1: np.ndarray
    occluded2: np.ndarray
    state1: np.ndarray
    state2: np.ndarray
    distances: np.ndarray
    epochs: int
    converged: bool
    stop_reason: StopReason
    delta: float
    weights1: np.ndarray
    weights2: np.ndarray


def schedule_value(v0: float, v1: float, t: float, schedule: str = "inverse") -> float:
    """Value of a schedule at iteration t (sec. 3: "inversely proportional to the iteration
    number ... after reaching the minimum, the function remains constant").

    The same compiled function sets alpha, rho and delta in the training kernel.

    Parameters
    ----------
    v0, v1 : float
        Initial value and floor.
    t : float
        Iteration number, from 1 (epochs or presentations, see ``DacConfig.time_unit``).
    schedule : {"inverse", "constant"}

    Returns
    -------
    float
        ``max(v0 / t, v1)`` for "inverse", ``v0`` for "constant".
    """
    if schedule not in SCHEDULES:
        raise ValueError(f"schedule must be one of {SCHEDULES}, got {schedule!r}")
    return som.schedule(float(v0), float(v1), float(t), schedule == "inverse")


def delta_heuristic(
    attr1: np.ndarray,
    attr2: np.ndarray,
    factor: float = 1.15,
    *,
    max_pairs: int = 2_000_000,
    seed: int = 0,
) -> float:
    """The paper's constant delta: ``k * (mean(D) - std(D))`` over all pairwise distances D of
    the merged training sets (sec. 2, last paragraph; k in [1.1, 1.2]).

    Parameters
    ----------
    attr1, attr2 : (N1, d), (N2, d) float
        The two training sets (attribute-space units).
    factor : float
        k.
    max_pairs : int
        Above this many pairs, a seeded uniform sample of that many pairs is used; memory
        stays O(N) either way (the moments are accumulated pair by pair).
    seed : int
        Seeds that sample.

    Returns
    -------
    float
        delta in attribute-space units; the mean distance when ``std >= mean``, 1.0 with
        fewer than two vectors.
    """
    merged = np.vstack([np.asarray(attr1, np.float64), np.asarray(attr2, np.float64)])
    n = merged.shape[0]
    if n < 2:
        return 1.0
    pairs = n * (n - 1) // 2
    if pairs > max_pairs:
        rng = np.random.default_rng(seed)
        i = rng.integers(0, n, max_pairs)
        j = (i + rng.integers(1, n, max_pairs)) % n
    else:
        i = j = np.zeros(0, np.int64)
    total, total2, count = som.pair_distance_moments(merged, i, j)
    mean = total / count
    std = np.sqrt(max(total2 / count - mean * mean, 0.0))
    d_min = mean - std if mean > std else mean
    return float(factor * d_min) if d_min > 0 else 1.0


def neighbourhood_gain(dist2: np.ndarray, rho: float) -> np.ndarray:
    """Eq. (2)'s Gaussian as the kernels compute it: ``exp(-dist2 / (2 rho^2))`` for
    ``dist2 <= (4 rho)^2`` (from a table, relative error < 2e-7), 0 beyond.

    dist2 : (...) float, squared distances (px^2 on the lattice). Returns the same shape.
    """
    dist2 = np.asarray(dist2, np.float64)
    inside = dist2 <= 16.0 * rho * rho
    u = np.where(inside, dist2, 0.0) * (1.0 / (2.0 * rho * rho)) * som.EXP_STEPS_PER_UNIT
    j = u.astype(np.int64)
    table = som.EXP_TABLE[j] + (u - j) * (som.EXP_TABLE[j + 1] - som.EXP_TABLE[j])
    return np.where(inside, table, 0.0)


#: Largest magnitude accepted in positions (px) and attributes: squared distances of such
#: values stay finite, and grid extents stay far from overflow.
MAX_MAGNITUDE = 1e12


def _validate(name: str, array: ArrayLike, columns: int | None) -> np.ndarray:
    array = np.asarray(array, dtype=np.float64)
    if array.ndim != 2 or (columns is not None and array.shape[1] != columns):
        want = f"(N, {columns})" if columns is not None else "(N, d)"
        raise ValueError(f"{name} must have shape {want}, got {array.shape}")
    if array.size and not -MAX_MAGNITUDE <= array.min() <= array.max() <= MAX_MAGNITUDE:
        # (NaN fails every comparison) which value, for the message:
        if not np.all(np.isfinite(array)):
            bad = np.argwhere(~np.isfinite(array))[0]
            raise ValueError(f"{name} contains NaN or inf (first at row {bad[0]}, column {bad[1]})")
        bad = np.argwhere(np.abs(array) > MAX_MAGNITUDE)[0]
        raise ValueError(
            f"{name} has a value beyond +-{MAX_MAGNITUDE:g} (first at row "
            f"{bad[0]}, column {bad[1]}: {array[bad[0], bad[1]]:g})"
        )
    return array


def match(
    pos1: ArrayLike,
    attr1: ArrayLike,
    pos2: ArrayLike,
    attr2: ArrayLike,
    *,
    config: DacConfig | None = None,
    deadline: float | None = None,
    cancel: Callable[[], bool] | None = None,
    **overrides: Any,
) -> DacResult:
    """Match two feature sets with DAC.

    Parameters
    ----------
    pos1, pos2 : (N1, 2), (N2, 2) float
        Feature positions in pixels (x = column, y = row): the two maps' lattices.
    attr1, attr2 : (N1, d), (N2, d) float
        Attribute vectors (already normalised/weighted): inputs and initial weights.
    config : DacConfig, optional
    deadline : float, optional
        A ``time.perf_counter()`` value: once it has passed, DAC stops before its next block
        of presentations and returns what it has (``stop_reason="deadline"``, not converged).
        The presentations of an unfinished half epoch keep their states; no occlusion is
        inferred from it. Without a deadline (or before it) results do not depend on time.
    cancel : callable, optional
        Called without arguments where the deadline is checked (every few ms); once it
        returns True, DAC stops as at the deadline, with ``stop_reason="cancelled"``. For a
        caller that shuts down (``threading.Event().is_set``). The kernels run without the
        GIL, so other threads, signal handlers among them, run meanwhile.
    **overrides
        Any :class:`DacConfig` field, e.g. ``alpha=(0.3, 0.03)``, ``rho=(150, 3)``,
        ``delta=(300, 3)`` or ``None``, ``schedule="inverse"``, ``max_epochs=10``, ``seed=0``.

    Returns
    -------
    DacResult

    Raises
    ------
    ValueError
        Shapes that do not fit, NaN or inf anywhere, a value beyond :data:`MAX_MAGNITUDE`,
        invalid parameters.

    Examples
    --------
    Two features each side, listed in opposite orders; a third in image 1 has no
    counterpart and ends up occluded:

    >>> import numpy as np
    >>> pos1 = np.array([[10.0, 10.0], [50.0, 10.0], [30.0, 40.0]])
    >>> pos2 = np.array([[51.0, 10.0], [11.0, 10.0]])
    >>> attr1 = np.array([[0.0, 0.0], [10.0, 0.0], [100.0, 100.0]])
    >>> attr2 = np.array([[10.2, 0.1], [0.1, -0.2]])
    >>> result = match(pos1, attr1, pos2, attr2, rho=(20.0, 1.0), delta=(5.0, 5.0))
    >>> result.matches.tolist(), result.occluded1.tolist()
    ([[0, 1], [1, 0]], [False, False, True])
    """
    config = replace(config or DacConfig(), **overrides)
    pos1, attr1, pos2, attr2 = _checked_inputs(pos1, attr1, pos2, attr2)
    n1, n2 = len(pos1), len(pos2)
    delta = config.delta
    if delta is None:
        value = delta_heuristic(attr1, attr2, config.delta_factor, seed=config.seed)
        delta = (value, value)
    if n1 == 0 or n2 == 0:
        return _empty_result(attr1, attr2, delta[0])

    rng = np.random.default_rng(config.seed)
    w12, w21 = attr1.copy(), attr2.copy()  # NN12 neurons = image 1, NN21 neurons = image 2
    occluded1, occluded2 = np.zeros(n1, bool), np.zeros(n2, bool)
    state1, state2 = np.full(n1, -1, np.int64), np.full(n2, -1, np.int64)
    training = _training(config, delta, attr1.shape[1], deadline, cancel)
    nn12 = MapStorage.of(w12, pos1)  # neurons = image 1's features
    nn21 = MapStorage.of(w21, pos2)
    t = 0
    stop_reason: StopReason = "max_epochs"
    epoch = 0
    floors_reached_at = _floor_epoch(config, delta)
    for epoch in range(1, int(config.max_epochs) + 1):
        before = (state1.copy(), state2.copy())
        # NN21 half epoch: image 1's training set into NN21 (neurons = image 2), coupled NN12.
        order = rng.permutation(np.flatnonzero(~occluded1))
        t, stopped = timed_half_epoch(
            training, order, attr1, attr2, nn21, ~occluded2, nn12, ~occluded1, state1, t, epoch
        )
        if stopped:
            stop_reason = stopped
            break
        occluded1 |= state1 < 0  # occlusion map 1; inactivates NN12 neuron i too
        # NN12 half epoch: image 2's training set into NN12 (neurons = image 1), coupled NN21.
        order = rng.permutation(np.flatnonzero(~occluded2))
        t, stopped = timed_half_epoch(
            training, order, attr2, attr1, nn12, ~occluded1, nn21, ~occluded2, state2, t, epoch
        )
        if stopped:
            stop_reason = stopped
            break
        occluded2 |= state2 < 0
        state1[occluded1] = -1
        state2[occluded2] = -1
        if _all_confirmed(state1, state2, occluded1, occluded2):
            stop_reason = "converged"
            break
        if (
            epoch >= floors_reached_at
            and np.array_equal(before[0], state1)
            and np.array_equal(before[1], state2)
        ):
            stop_reason = "stalled"
            break
    return _result(
        attr1, attr2, state1, state2, occluded1, occluded2, epoch, stop_reason, delta[0], w12, w21
    )


def _training(
    config: DacConfig,
    delta: tuple[float, float],
    d: int,
    deadline: float | None,
    cancel: Callable[[], bool] | None,
) -> Training:
    """The run's settings from ``config``, ``delta`` (initial, floor; after the heuristic)
    and the attributes' dimension ``d``; ValueError for spatial columns beyond d.
    """
    moving_columns = np.arange(d)
    if config.spatial_columns is not None:
        if max(config.spatial_columns, default=-1) >= d:
            raise ValueError(
                f"spatial_columns {config.spatial_columns} exceed the {d} attribute columns"
            )
        moving_columns = np.unique(np.asarray(config.spatial_columns, np.int64))
    rule = LearningRule(
        moving_columns,
        config.schedule == "inverse",
        config.time_unit == "presentation",
        config.neighbourhood == "weights",
        config.update == "displacement",
    )
    gate_columns = config.spatial_columns
    if gate_columns is not None and len(gate_columns) != 2:
        gate_columns = None
    schedules = Schedules(*map(float, (*config.alpha, *config.rho, *delta)))
    use_field = (
        config.neighbourhood_field
        and config.update == "displacement"
        and config.neighbourhood == "lattice"
        and config.time_unit == "epoch"
    )
    return Training(schedules, rule, gate_columns, use_field, deadline, cancel)


def _checked_inputs(
    pos1: ArrayLike, attr1: ArrayLike, pos2: ArrayLike, attr2: ArrayLike
) -> tuple[np.ndarray, ...]:
    """The four arrays as float64 after :func:`_validate`, with matching row counts."""
    pos1, pos2 = _validate("pos1", pos1, 2), _validate("pos2", pos2, 2)
    attr1 = _validate("attr1", attr1, None)
    attr2 = _validate("attr2", attr2, attr1.shape[1])
    if len(attr1) != len(pos1) or len(attr2) != len(pos2):
        raise ValueError(
            f"pos/attr row counts differ: pos1 {len(pos1)}, attr1 {len(attr1)}, "
            f"pos2 {len(pos2)}, attr2 {len(attr2)}"
        )
    return pos1, attr1, pos2, attr2


def _empty_result(attr1: np.ndarray, attr2: np.ndarray, delta: float) -> DacResult:
    """The result when one side has no feature: every feature occluded, no epoch run."""
    n1, n2 = len(attr1), len(attr2)
    return DacResult(
        np.zeros((0, 2), np.int64),
        np.ones(n1, bool),
        np.ones(n2, bool),
        np.full(n1, -1, np.int64),
        np.full(n2, -1, np.int64),
        np.zeros(0),
        0,
        True,
        "empty",
        float(delta),
        attr1.copy(),
        attr2.copy(),
    )


def _floor_epoch(config: DacConfig, delta: tuple[float, float]) -> float:
    """First epoch from which delta stays at its floor (inf if stalling is not checked, or if
    t counts presentations).
    """
    if not config.stop_when_stalled or config.time_unit != "epoch":
        return np.inf
    if config.schedule == "constant":
        return 1
    return np.ceil(delta[0] / delta[1]) if delta[1] < delta[0] else 1


def _all_confirmed(
    state1: np.ndarray, state2: np.ndarray, occluded1: np.ndarray, occluded2: np.ndarray
) -> bool:
    """Stop criterion: every non-occluded feature's winner points back to it, in both maps."""
    live1 = np.flatnonzero(~occluded1)
    live2 = np.flatnonzero(~occluded2)
    j = state1[live1]
    i = state2[live2]
    ok1 = np.all(j >= 0) and np.all(~occluded2[j]) and np.all(state2[j] == live1)
    ok2 = np.all(i >= 0) and np.all(~occluded1[i]) and np.all(state1[i] == live2)
    return bool(ok1 and ok2)


def _result(
    attr1: np.ndarray,
    attr2: np.ndarray,
    state1: np.ndarray,
    state2: np.ndarray,
    occluded1: np.ndarray,
    occluded2: np.ndarray,
    epochs: int,
    stop_reason: StopReason,
    delta: float,
    weights1: np.ndarray,
    weights2: np.ndarray,
) -> DacResult:
    i = np.flatnonzero(state1 >= 0)
    j = state1[i]
    mutual = (state2[j] == i) & ~occluded2[j]
    pairs = np.stack([i[mutual], j[mutual]], axis=1).astype(np.int64)
    distances = np.linalg.norm(attr1[pairs[:, 0]] - attr2[pairs[:, 1]], axis=1)
    return DacResult(
        pairs,
        occluded1.copy(),
        occluded2.copy(),
        state1.copy(),
        state2.copy(),
        distances,
        int(epochs),
        stop_reason == "converged",
        stop_reason,
        float(delta),
        weights1,
        weights2,
    )
