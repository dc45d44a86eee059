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
(bounded error, ``DacConfig.neighbourhood_field``); see the comments above the kernels.
:mod:`dac_ros.dac_reference` is the same algorithm in plain NumPy, which the kernels are
tested against.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import dataclass, replace
from typing import NamedTuple

import numpy as np
from numba import njit

__all__ = ["NEIGHBOURHOODS", "SCHEDULES", "TIME_UNITS", "UPDATES", "DacConfig", "DacResult",
           "delta_heuristic", "match", "neighbourhood_gain", "schedule_value"]

# The readings of what the paper leaves open (see DacConfig).
SCHEDULES = ("inverse", "constant")
TIME_UNITS = ("epoch", "presentation")
NEIGHBOURHOODS = ("lattice", "weights")
UPDATES = ("kohonen", "displacement")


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
    schedule: str = "inverse"
    time_unit: str = "epoch"
    neighbourhood: str = "lattice"
    update: str = "displacement"
    max_epochs: int = 10
    delta_factor: float = 1.15
    seed: int = 0
    stop_when_stalled: bool = True
    spatial_columns: tuple[int, ...] | None = None
    neighbourhood_field: bool = True

    @classmethod
    def paper(cls, **changes) -> "DacConfig":
        """The paper's settings (sec. 3): alpha 0.3 -> 0.03, rho 150 -> 3 px, delta from the
        heuristic, inverse schedules over epochs, eq. (1) as printed; ``changes`` override."""
        return cls(**{"alpha": (0.3, 0.03), "rho": (150.0, 3.0), "delta": None,
                      "update": "kohonen", **changes})

    def __post_init__(self):
        for name, allowed in (("schedule", SCHEDULES), ("time_unit", TIME_UNITS),
                              ("neighbourhood", NEIGHBOURHOODS), ("update", UPDATES)):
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
                f"spatial_columns must be column indices, got {self.spatial_columns!r}")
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
    stop_reason: str
    delta: float
    weights1: np.ndarray
    weights2: np.ndarray


@njit(cache=True, nogil=True)
def _schedule(v0: float, v1: float, t: float, inverse: bool) -> float:  # pragma: no cover
    if not inverse:
        return v0
    return max(v0 / max(t, 1.0), v1)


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
    return _schedule(float(v0), float(v1), float(t), schedule == "inverse")


@njit(cache=True, nogil=True)
def _pair_distance_moments(x, sample_i, sample_j):  # pragma: no cover
    """Sum and sum of squares of |x[i] - x[j]| over all pairs i < j, or the given sample."""
    total = 0.0
    total2 = 0.0
    count = 0
    if sample_i.shape[0] > 0:
        for q in range(sample_i.shape[0]):
            d = np.sqrt(np.sum((x[sample_i[q]] - x[sample_j[q]]) ** 2))
            total += d
            total2 += d * d
        return total, total2, sample_i.shape[0]
    n = x.shape[0]
    for i in range(n):
        for j in range(i + 1, n):
            s = 0.0
            for k in range(x.shape[1]):
                diff = x[i, k] - x[j, k]
                s += diff * diff
            d = np.sqrt(s)
            total += d
            total2 += d * d
            count += 1
    return total, total2, count


def delta_heuristic(attr1: np.ndarray, attr2: np.ndarray, factor: float = 1.15, *,
                    max_pairs: int = 2_000_000, seed: int = 0) -> float:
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
    total, total2, count = _pair_distance_moments(merged, i, j)
    mean = total / count
    std = np.sqrt(max(total2 / count - mean * mean, 0.0))
    d_min = mean - std if mean > std else mean
    return float(factor * d_min) if d_min > 0 else 1.0


# A presentation costs O(neighbourhood), not O(N), through two uniform grids:
#
# * The *gate* bins the trained map's active neurons by the current values of two weight
#   columns (``DacConfig.spatial_columns`` when it names two: the coordinate columns). The
#   squared distance in two columns is a lower bound of the full one, so a neuron outside the
#   cells within delta of the input in those columns cannot lie in the delta-sphere: searching
#   those cells finds the full scan's winner (ties go to the lowest index in both). A neuron is
#   re-binned when an update moves it across a cell border. Without two such columns the
#   winner search scans every active neuron.
# * The *lattice grid* bins each map's neurons by their fixed lattice positions (CSR arrays),
#   so the neighbourhood update visits only the cells within the 4-rho cutoff. Each neuron's
#   update depends on its own weights and the winner's (read before any update), so the visit
#   order does not change the result.
#
# A gate is the tuple (geometry, shape, head, following, preceding, cell_of): geometry =
# [origin of column c0, origin of c1, 1 / cell size]; shape = [c0, c1, nx, ny] (c0 = -1: no
# gate); head[cell] = first neuron of the cell, following/preceding = doubly linked lists,
# cell_of[m] = m's cell (-1 if not binned). A lattice grid is (geometry, shape, start, members):
# geometry = [x0, y0, 1 / cell size], shape = [nx, ny], the neurons of cell c are
# members[start[c]:start[c + 1]].

#: Gate cells are delta / 2 wide, widened by this factor so that float rounding never puts a
#: neuron within delta of the input more than two cells away.
_GATE_CELL_MARGIN = 1.0 + 1e-4


@njit(cache=True, nogil=True, inline="always")
def _cell(value, origin, inverse_size, count):  # pragma: no cover
    """Index of the grid cell holding ``value`` along one axis, clamped to [0, count - 1].
    The clamp is done in floating point, before the conversion to int, so that a value far
    outside the grid cannot overflow it (truncation equals floor here: negative positions
    clamp to 0 either way)."""
    position = (value - origin) * inverse_size
    if position >= count - 1:  # also catches +inf
        return count - 1
    if not position > 0.0:  # also catches NaN
        return 0
    return int(position)


@njit(cache=True, nogil=True, inline="always")
def _reach(distance, inverse_size, count):  # pragma: no cover
    """Cells to search each side of a cell to cover ``distance``: ``ceil(distance /
    size)``, at most ``count`` (every cell), computed in floating point before the int."""
    cells = np.ceil(distance * inverse_size + 1e-6)
    return int(cells) if cells < count else count


# exp(-u) for u in [0, 8] (the 4-rho cutoff), linearly interpolated: relative error < 2e-7,
# a third of the cost of exp() in the neighbourhood loop.
_EXP_STEPS_PER_UNIT = 1024
_EXP_TABLE = np.exp(-np.arange(8 * _EXP_STEPS_PER_UNIT + 2) / _EXP_STEPS_PER_UNIT)


@njit(cache=True, nogil=True, inline="always")
def _gaussian(dist2, inverse):  # pragma: no cover
    """``exp(-dist2 * inverse)`` for ``dist2 * inverse`` in [0, 8], from the table. Every
    caller cuts off at ``dist2 <= 16 rho^2`` with ``inverse = 1 / (2 rho^2)`` (or tighter),
    so u <= 8 * steps up to rounding and j + 1 <= 8 * steps + 1, the table's last index."""
    u = dist2 * inverse * _EXP_STEPS_PER_UNIT
    j = int(u)
    return _EXP_TABLE[j] + (u - j) * (_EXP_TABLE[j + 1] - _EXP_TABLE[j])


def neighbourhood_gain(dist2: np.ndarray, rho: float) -> np.ndarray:
    """Eq. (2)'s Gaussian as the kernels compute it: ``exp(-dist2 / (2 rho^2))`` for
    ``dist2 <= (4 rho)^2`` (from a table, relative error < 2e-7), 0 beyond.

    dist2 : (...) float, squared distances (px^2 on the lattice). Returns the same shape.
    """
    dist2 = np.asarray(dist2, np.float64)
    inside = dist2 <= 16.0 * rho * rho
    u = np.where(inside, dist2, 0.0) * (1.0 / (2.0 * rho * rho)) * _EXP_STEPS_PER_UNIT
    j = u.astype(np.int64)
    table = _EXP_TABLE[j] + (u - j) * (_EXP_TABLE[j + 1] - _EXP_TABLE[j])
    return np.where(inside, table, 0.0)


@njit(cache=True, nogil=True, inline="always")
def _gate_rebin(gate, weights, m):  # pragma: no cover
    """Move neuron m to the gate cell of its current weights (no-op without a gate)."""
    geometry, shape, head, following, preceding, cell_of = gate
    if shape[0] < 0:
        return
    cell = (_cell(weights[m, shape[1]], geometry[1], geometry[2], shape[3]) * shape[2]
            + _cell(weights[m, shape[0]], geometry[0], geometry[2], shape[2]))
    old = cell_of[m]
    if cell == old:
        return
    if old >= 0:  # unlink
        if preceding[m] >= 0:
            following[preceding[m]] = following[m]
        else:
            head[old] = following[m]
        if following[m] >= 0:
            preceding[following[m]] = preceding[m]
    following[m] = head[cell]
    preceding[m] = -1
    if head[cell] >= 0:
        preceding[head[cell]] = m
    head[cell] = m
    cell_of[m] = cell


@njit(cache=True, nogil=True)
def _gate_fill(gate, weights, active):  # pragma: no cover
    """Bin every active neuron (the gate's arrays are reset first)."""
    head, cell_of = gate[2], gate[5]
    head[:] = -1
    cell_of[:] = -1
    for m in range(weights.shape[0]):
        if active[m]:
            _gate_rebin(gate, weights, m)


@njit(cache=True, nogil=True, inline="always")
def _closer(weights, m, x, best, best_d2, offset):  # pragma: no cover
    """(best, best_d2) after comparing neuron m, whose weights are ``weights[m] + offset``: its
    squared distance to x is summed column by column and abandoned once it exceeds best_d2;
    equal distances go to the lower index."""
    s = 0.0
    for k in range(x.shape[0]):
        diff = weights[m, k] + offset[k] - x[k]
        s += diff * diff
        if s > best_d2:
            return best, best_d2
    if s < best_d2 or m < best:
        return m, s
    return best, best_d2


@njit(cache=True, nogil=True, inline="always")
def _winner(weights, active, x, radius, gate, field, offset):  # pragma: no cover
    """The nearest active neuron whose squared distance to x is at most radius^2, or -1.
    With a field, a neuron's weights are its stored ones plus the field at its lattice
    position (``offset`` is the scratch vector for that, zero outside the moving columns)."""
    geometry, shape, head, following = gate[0], gate[1], gate[2], gate[3]
    with_field = field[1][0] > 0
    best = -1
    best_d2 = np.nextafter(radius * radius, np.inf)
    if shape[0] < 0:
        for m in range(weights.shape[0]):
            if active[m]:
                if with_field:
                    _field_offset(field, m, offset)
                best, best_d2 = _closer(weights, m, x, best, best_d2, offset)
        return best
    nx, ny = shape[2], shape[3]
    # stored and current weights differ by at most 1.25^2 (the Catmull-Rom weights' absolute
    # sum) times the largest field value
    slack = _CATMULL_ROM_GAIN * field[3][0] if with_field else 0.0
    reach = _reach(radius + slack, geometry[2], max(nx, ny))
    cx = _cell(x[shape[0]], geometry[0], geometry[2], nx)
    cy = _cell(x[shape[1]], geometry[1], geometry[2], ny)
    for gy in range(max(cy - reach, 0), min(cy + reach, ny - 1) + 1):
        for gx in range(max(cx - reach, 0), min(cx + reach, nx - 1) + 1):
            m = head[gy * nx + gx]
            while m >= 0:
                if with_field:
                    _field_offset(field, m, offset)
                best, best_d2 = _closer(weights, m, x, best, best_d2, offset)
                m = following[m]
    return best


# --- The displacement field of broad neighbourhoods ----------------------------------------
# While rho is large, every presentation moves most neurons: with the displacement update a
# neighbour m moves by alpha G(r_m - r_win) step in the moving columns, a smooth function of
# its lattice position. Such epochs accumulate these moves as a field sampled on a grid of
# rho / 2 spacing over the lattice (each event adds the Gaussian's samples within 3 rho, cut
# off per axis: 13 x 13 nodes, whatever N), and read it at a neuron with bicubic Catmull-Rom
# interpolation. The interpolated Gaussian differs from the exact one by at most 0.0077 (at
# any offset) and the cut-off at 3 rho drops at most G(3 rho) = 0.011: each neighbour's move
# is within 1.2 % of alpha |step| of eq. (1)'s (1.13 % is the worst seen in 40 random events
# of 4000 neurons; test_dac.py asserts the bound). The winner's own move is exact (its stored
# weights take the update minus what the field gives it). The field is added into the stored
# weights (baked) at the end of every kernel call, and sooner when its largest value could move
# a neuron across a gate cell.
#
# A field is the tuple (geometry, shape, values, bound, node, wx, wy, moving_columns, gx, gy):
# geometry = [x0, y0, 1 / spacing] (px); shape = [nx, ny] ([0, 0]: no field); values
# (n_moving, nx * ny), one row per moving column; bound[0] >= every |value| (the sum of the
# events' largest increments, tightened to the true maximum before it would force a bake);
# node[m] = the first of the 4 x 4 nodes around
# neuron m, wx[m] and wy[m] their Catmull-Rom weights (4 each); gx, gy scratch (nx), (ny).

#: Field spacing = rho / this.
_FIELD_NODES_PER_RHO = 2
#: Upper bound of the sum of |Catmull-Rom weights| over a 4 x 4 stencil (1.25 per axis).
_CATMULL_ROM_GAIN = 1.5625
#: Nodes each side of the winner's that an event updates: those within 3 rho (the others stay
#: zero: the sampled Gaussian is cut off there, per axis).
_FIELD_REACH = 3 * _FIELD_NODES_PER_RHO
#: A field has at most this many nodes per active neuron (plus 4096), or is not used.
_FIELD_NODES_PER_NEURON = 16
#: Measured here (bench/dac_speed.py): moving one neighbour exactly (scattered reads, the gate
#: re-binning) costs about as much as updating this many field nodes (contiguous).
_NEIGHBOUR_COST_IN_NODES = 10


@njit(cache=True, nogil=True, inline="always")
def _field_offset(field, m, offset):  # pragma: no cover
    """Write the field at neuron m into ``offset``'s moving columns."""
    nx, values, node, wx, wy, moving_columns = field[1][0], field[2], field[4], field[5], \
        field[6], field[7]
    base = node[m]
    for q in range(moving_columns.shape[0]):
        column = values[q]
        total = 0.0
        for b in range(4):
            row = base + b * nx
            total += wy[m, b] * (wx[m, 0] * column[row] + wx[m, 1] * column[row + 1]
                                 + wx[m, 2] * column[row + 2] + wx[m, 3] * column[row + 3])
        offset[moving_columns[q]] = total


@njit(cache=True, nogil=True)
def _field_bake(field, weights, active, offset):  # pragma: no cover
    """Add the field into the active neurons' stored weights and clear it."""
    if field[1][0] == 0:
        return
    moving_columns = field[7]
    for m in range(weights.shape[0]):
        if active[m]:
            _field_offset(field, m, offset)
            for q in range(moving_columns.shape[0]):
                k = moving_columns[q]
                weights[m, k] += offset[k]
    field[2][:] = 0.0
    field[3][0] = 0.0
    offset[:] = 0.0


@njit(cache=True, nogil=True, inline="always")
def _learn_on_field(weights, lattice, winner, x, alpha, rho, field, gate, step,
                    offset):  # pragma: no cover
    """The displacement update of a broad neighbourhood: the winner exactly, its neighbours
    through the field (see above)."""
    geometry, shape, values, bound, node, wx, wy, moving_columns, gx, gy = field
    nx, ny = shape[0], shape[1]
    _field_offset(field, winner, offset)
    for k in range(weights.shape[1]):
        step[k] = x[k] - (weights[winner, k] + offset[k])
    inverse = 1.0 / (2.0 * rho * rho)
    spacing = 1.0 / geometry[2]
    px, py = lattice[winner, 0], lattice[winner, 1]
    ci = int((px - geometry[0]) * geometry[2])
    cj = int((py - geometry[1]) * geometry[2])
    i_lo, i_hi = max(ci - _FIELD_REACH, 0), min(ci + _FIELD_REACH, nx - 1)
    j_lo, j_hi = max(cj - _FIELD_REACH, 0), min(cj + _FIELD_REACH, ny - 1)
    cutoff = (_FIELD_REACH / _FIELD_NODES_PER_RHO * rho) ** 2
    for i in range(i_lo, i_hi + 1):
        dist2 = (geometry[0] + i * spacing - px) ** 2
        gx[i] = _gaussian(dist2, inverse) if dist2 <= cutoff else 0.0
    for j in range(j_lo, j_hi + 1):
        dist2 = (geometry[1] + j * spacing - py) ** 2
        gy[j] = alpha * _gaussian(dist2, inverse) if dist2 <= cutoff else 0.0
    largest = 0.0
    if moving_columns.shape[0] == 2:  # the pipeline's case (x, y): both columns in one pass
        first, second = values[0], values[1]
        change0, change1 = step[moving_columns[0]], step[moving_columns[1]]
        largest = max(abs(change0), abs(change1))
        for j in range(j_lo, j_hi + 1):
            row = j * nx
            g0, g1 = gy[j] * change0, gy[j] * change1
            for i in range(i_lo, i_hi + 1):
                first[row + i] += g0 * gx[i]
                second[row + i] += g1 * gx[i]
    else:
        for q in range(moving_columns.shape[0]):
            column = values[q]
            change = step[moving_columns[q]]
            largest = max(largest, abs(change))
            for j in range(j_lo, j_hi + 1):
                row = j * nx
                g = gy[j] * change
                for i in range(i_lo, i_hi + 1):
                    column[row + i] += g * gx[i]
    bound[0] += alpha * largest
    # What the field now gives the winner, alpha * G_interpolated(0) * step, is taken out of
    # its stored weights so that it moves by exactly alpha * step.
    i0, j0 = node[winner] % nx, node[winner] // nx
    own_x = wx[winner, 0] * gx[i0] + wx[winner, 1] * gx[i0 + 1] + wx[winner, 2] * gx[i0 + 2] \
        + wx[winner, 3] * gx[i0 + 3]
    own_y = wy[winner, 0] * gy[j0] + wy[winner, 1] * gy[j0 + 1] + wy[winner, 2] * gy[j0 + 2] \
        + wy[winner, 3] * gy[j0 + 3]
    for k in range(weights.shape[1]):
        weights[winner, k] += alpha * step[k]
    for q in range(moving_columns.shape[0]):
        k = moving_columns[q]
        weights[winner, k] -= own_x * own_y * step[k]
    _gate_rebin(gate, weights, winner)


@njit(cache=True, nogil=True, inline="always")
def _move(weights, m, winner, gain, x, step, displacement, moving_columns):  # pragma: no cover
    """Eq. (1) for one neuron: the winner in every column, a neighbour in the moving ones."""
    if m == winner:
        for k in range(weights.shape[1]):
            weights[m, k] += gain * step[k]
    elif displacement:
        for q in range(moving_columns.shape[0]):
            k = moving_columns[q]
            weights[m, k] += gain * step[k]
    else:
        for q in range(moving_columns.shape[0]):
            k = moving_columns[q]
            weights[m, k] += gain * (x[k] - weights[m, k])


@njit(cache=True, nogil=True, inline="always")
def _learn(weights, lattice, active, winner, x, alpha, rho, on_weights, displacement,
           moving_columns, grid, gate, field, step, winner_weight, offset):  # pragma: no cover
    """Update the winner and its Gaussian neighbourhood towards input x (eq. 1-2):
    ``G = exp(-dist^2 / (2 rho^2))``, 0 beyond 4 rho, dist between lattice positions (or weights
    with ``on_weights``); neighbours only in ``moving_columns`` (int array). ``step`` and
    ``winner_weight`` are scratch vectors of length d, ``offset`` too (zero outside the moving
    columns). With a field (broad neighbourhoods, see
    above) the neighbours move through it."""
    if field[1][0] > 0:
        _learn_on_field(weights, lattice, winner, x, alpha, rho, field, gate, step, offset)
        return
    d = weights.shape[1]
    for k in range(d):
        winner_weight[k] = weights[winner, k]
        step[k] = x[k] - winner_weight[k]
    inverse = 1.0 / (2.0 * rho * rho)
    cutoff = 16.0 * rho * rho
    gate_moves = False
    if gate[1][0] >= 0:
        for q in range(moving_columns.shape[0]):
            k = moving_columns[q]
            gate_moves = gate_moves or k == gate[1][0] or k == gate[1][1]
    if on_weights:
        for m in range(weights.shape[0]):
            if not active[m]:
                continue
            dist2 = 0.0
            for k in range(d):
                diff = weights[m, k] - winner_weight[k]
                dist2 += diff * diff
            if dist2 <= cutoff:
                _move(weights, m, winner, alpha * _gaussian(dist2, inverse), x, step,
                      displacement, moving_columns)
                if gate_moves or m == winner:
                    _gate_rebin(gate, weights, m)
        return
    geometry, shape, start, members = grid
    nx, ny = shape[0], shape[1]
    reach = _reach(4.0 * rho, geometry[2], max(nx, ny))
    cx = _cell(lattice[winner, 0], geometry[0], geometry[2], nx)
    cy = _cell(lattice[winner, 1], geometry[1], geometry[2], ny)
    wx, wy = lattice[winner, 0], lattice[winner, 1]
    for gy in range(max(cy - reach, 0), min(cy + reach, ny - 1) + 1):
        for gx in range(max(cx - reach, 0), min(cx + reach, nx - 1) + 1):
            cell = gy * nx + gx
            for q in range(start[cell], start[cell + 1]):
                m = members[q]
                if not active[m]:
                    continue
                dist2 = (lattice[m, 0] - wx) ** 2 + (lattice[m, 1] - wy) ** 2
                if dist2 <= cutoff:
                    _move(weights, m, winner, alpha * _gaussian(dist2, inverse), x, step,
                          displacement, moving_columns)
                    if gate_moves or m == winner:
                        _gate_rebin(gate, weights, m)


@njit(cache=True, nogil=True)
def _half_epoch(order, inputs, twin_inputs, map_weights, map_lattice, map_active, map_grid,
                map_gate, map_field, twin_weights, twin_lattice, twin_active, twin_grid, no_gate,
                twin_field, state, t, epoch, a0, a1, r0, r1, d0, d1, inverse, per_presentation,
                on_weights, displacement, moving_columns):  # pragma: no cover
    """Present ``inputs[order]`` to one map, with the coupled learning in its twin map.

    ``map_*`` is the map being trained (neurons = the other image's features); ``twin_*`` the
    map whose neurons are the presented features (its input for neuron i is
    ``twin_inputs[winner]``). Writes ``state[i]`` (winner or -1). Returns the updated t.
    On return both maps' weights are current (their fields baked).
    """
    d = inputs.shape[1]
    step = np.empty(d)
    winner_weight = np.empty(d)
    offset = np.zeros(d)
    gate_size = 1.0 / map_gate[0][2] if map_gate[1][0] >= 0 else np.inf
    for q in range(order.shape[0]):
        i = order[q]
        t += 1
        clock = t if per_presentation else epoch
        alpha = _schedule(a0, a1, clock, inverse)
        rho = _schedule(r0, r1, clock, inverse)
        delta = _schedule(d0, d1, clock, inverse)
        best = _winner(map_weights, map_active, inputs[i], delta, map_gate, map_field, offset)
        state[i] = best
        if best < 0:
            continue
        _learn(map_weights, map_lattice, map_active, best, inputs[i], alpha, rho, on_weights,
               displacement, moving_columns, map_grid, map_gate, map_field, step,
               winner_weight, offset)
        if _CATMULL_ROM_GAIN * map_field[3][0] > gate_size:
            map_field[3][0] = np.abs(map_field[2]).max()
            if _CATMULL_ROM_GAIN * map_field[3][0] > gate_size:
                _field_bake(map_field, map_weights, map_active, offset)
                _gate_fill(map_gate, map_weights, map_active)
        # Coupling: in the twin map, neuron i learns from input vector `best` if its weight
        # lies inside the delta-sphere centred at that input.
        if twin_field[1][0] > 0:
            _field_offset(twin_field, i, offset)
        s = 0.0
        for k in range(d):
            diff = twin_weights[i, k] + offset[k] - twin_inputs[best, k]
            s += diff * diff
        if s <= delta * delta:
            _learn(twin_weights, twin_lattice, twin_active, i, twin_inputs[best], alpha, rho,
                   on_weights, displacement, moving_columns, twin_grid, no_gate, twin_field,
                   step, winner_weight, offset)
    _field_bake(map_field, map_weights, map_active, offset)
    _field_bake(twin_field, twin_weights, twin_active, offset)
    return t


def _lattice_grid(lattice: np.ndarray):
    """The lattice grid of one map (see above): cells holding about two neurons each."""
    low = lattice.min(axis=0)
    extent = lattice.max(axis=0) - low
    size = max(float(np.sqrt(2.0 * (extent[0] + 1.0) * (extent[1] + 1.0) / len(lattice))), 1e-6)
    shape = (extent / size).astype(np.int64) + 1
    cells = (np.minimum(((lattice - low) / size).astype(np.int64), shape - 1)
             @ np.array([1, shape[0]]))
    start = np.zeros(shape[0] * shape[1] + 1, np.int64)
    np.cumsum(np.bincount(cells, minlength=shape[0] * shape[1]), out=start[1:])
    members = np.argsort(cells, kind="stable").astype(np.int64)
    return np.array([low[0], low[1], 1.0 / size]), shape, start, members


def _empty_gate(n: int):
    """A gate that gates nothing (full scan); its arrays are sized for n neurons."""
    return (np.zeros(3), np.array([-1, -1, 1, 1], np.int64), np.full(1, -1, np.int64),
            np.full(n, -1, np.int64), np.full(n, -1, np.int64), np.full(n, -1, np.int64))


def _gate(weights: np.ndarray, active: np.ndarray, columns, delta: float, arrays=None):
    """A filled gate on ``columns`` (two) for the active neurons, cells delta / 2 wide (fewer,
    wider cells when that would make more than 16 per active neuron); an empty gate without
    columns. ``arrays`` = (head, following, preceding, cell_of) to reuse, from _gate_arrays."""
    if columns is None or len(columns) != 2 or not active.any():
        return _empty_gate(len(weights))
    first, second = weights[:, columns[0]][active], weights[:, columns[1]][active]
    low = np.array([first.min(), second.min()])
    extent = np.array([first.max(), second.max()]) - low
    head, following, preceding, cell_of = arrays or _gate_arrays(len(weights))
    limit = min(16 * int(active.sum()) + 16, len(head))
    size, (nx, ny) = _gate_cells(extent, delta / 2.0 * _GATE_CELL_MARGIN, limit)
    gate = (np.array([low[0], low[1], 1.0 / size]),
            np.array([columns[0], columns[1], nx, ny], np.int64),
            head[:nx * ny], following, preceding, cell_of)
    _gate_fill(gate, weights, active)
    return gate


def _gate_cells(extent: np.ndarray, size: float, limit: int) -> tuple[float, tuple[int, int]]:
    """Cell size and cell counts (nx, ny) of a gate over ``extent`` (2,), with ``nx * ny <=
    limit`` whatever the extent (one axis of zero extent, a huge one, rounding).

    Cells are ``size`` wide unless ``floor(extent / size) + 1`` cells per axis would make
    more than ``limit``; then they are widened by ``sqrt(cells / limit)``, and if that is not
    enough (the ``+ 1`` per axis: one axis of small extent) to the smallest width s for which
    ``(e0 / s + 1) (e1 / s + 1) <= limit``. The counts are finally clamped so that the product
    never exceeds ``limit``: :func:`_cell` clamps every index into the last cell, so a clamped
    count only puts more neurons into the border cells, and the search stays exact.
    """
    with np.errstate(over="ignore", invalid="ignore"):
        counts = np.floor(extent / size) + 1
        if not counts.prod() <= limit:  # also when not finite
            size *= np.sqrt(counts.prod() / limit)
            counts = np.floor(extent / size) + 1
        if not counts.prod() <= limit:
            e0, e1 = float(extent[0]), float(extent[1])
            room = limit - 1.0
            size = max(size, ((e0 + e1) + np.sqrt((e0 + e1) ** 2 + 4.0 * e0 * e1 * room))
                       / (2.0 * room))
            counts = np.floor(extent / size) + 1
    nx = int(min(counts[0], limit)) if np.isfinite(counts[0]) else limit
    ny = int(min(counts[1], limit // nx)) if np.isfinite(counts[1]) else limit // nx
    return size, (max(nx, 1), max(ny, 1))


def _gate_arrays(n: int):
    """Storage for the gates of a map of n neurons: head (for up to 16 n + 16 cells), the
    linked lists and the cell of each neuron."""
    return (np.full(16 * n + 16, -1, np.int64), np.full(n, -1, np.int64),
            np.full(n, -1, np.int64), np.full(n, -1, np.int64))


#: Largest magnitude accepted in positions (px) and attributes: squared distances of such
#: values stay finite, and grid extents stay far from overflow.
MAX_MAGNITUDE = 1e12


def _validate(name: str, array, columns: int | None) -> np.ndarray:
    array = np.asarray(array, dtype=np.float64)
    if array.ndim != 2 or (columns is not None and array.shape[1] != columns):
        want = f"(N, {columns})" if columns is not None else "(N, d)"
        raise ValueError(f"{name} must have shape {want}, got {array.shape}")
    if not np.all(np.isfinite(array)):
        bad = np.argwhere(~np.isfinite(array))[0]
        raise ValueError(f"{name} contains NaN or inf (first at row {bad[0]}, column {bad[1]})")
    if array.size and np.abs(array).max() > MAX_MAGNITUDE:
        bad = np.argwhere(np.abs(array) > MAX_MAGNITUDE)[0]
        raise ValueError(f"{name} has a value beyond +-{MAX_MAGNITUDE:g} (first at row "
                         f"{bad[0]}, column {bad[1]}: {array[bad[0], bad[1]]:g})")
    return array


#: Neuron visits per call of the half-epoch kernel (presentations x neurons visited by one):
#: between calls ``match`` checks its deadline, so one call takes a few ms whatever N is.
_NEURON_VISITS_PER_CALL = 2**18
#: Neurons one presentation visits when the gate and the lattice grid (or the field) bound it.
_GATED_VISITS_PER_PRESENTATION = 256


def match(pos1, attr1, pos2, attr2, *, config: DacConfig | None = None,
          deadline: float | None = None, cancel: Callable[[], bool] | None = None,
          **overrides) -> DacResult:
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
    pos1, pos2 = _validate("pos1", pos1, 2), _validate("pos2", pos2, 2)
    attr1 = _validate("attr1", attr1, None)
    attr2 = _validate("attr2", attr2, attr1.shape[1])
    n1, n2 = len(pos1), len(pos2)
    if len(attr1) != n1 or len(attr2) != n2:
        raise ValueError(f"pos/attr row counts differ: pos1 {n1}, attr1 {len(attr1)}, "
                         f"pos2 {n2}, attr2 {len(attr2)}")
    delta = config.delta
    if delta is None:
        value = delta_heuristic(attr1, attr2, config.delta_factor, seed=config.seed)
        delta = (value, value)
    empty = DacResult(np.zeros((0, 2), np.int64), np.ones(n1, bool), np.ones(n2, bool),
                      np.full(n1, -1, np.int64), np.full(n2, -1, np.int64), np.zeros(0),
                      0, True, "empty", float(delta[0]), attr1.copy(), attr2.copy())
    if n1 == 0 or n2 == 0:
        return empty

    rng = np.random.default_rng(config.seed)
    w12, w21 = attr1.copy(), attr2.copy()  # NN12 neurons = image 1, NN21 neurons = image 2
    occluded1, occluded2 = np.zeros(n1, bool), np.zeros(n2, bool)
    state1, state2 = np.full(n1, -1, np.int64), np.full(n2, -1, np.int64)
    moving_columns = np.arange(attr1.shape[1])
    if config.spatial_columns is not None:
        if max(config.spatial_columns, default=-1) >= attr1.shape[1]:
            raise ValueError(f"spatial_columns {config.spatial_columns} exceed the "
                             f"{attr1.shape[1]} attribute columns")
        moving_columns = np.unique(np.asarray(config.spatial_columns, np.int64))
    flags = dict(moving_columns=moving_columns, inverse=config.schedule == "inverse",
                 per_presentation=config.time_unit == "presentation",
                 on_weights=config.neighbourhood == "weights",
                 displacement=config.update == "displacement")
    gate_columns = config.spatial_columns
    if gate_columns is not None and len(gate_columns) != 2:
        gate_columns = None
    schedules = (*config.alpha, *config.rho, *delta)
    use_field = (config.neighbourhood_field and config.update == "displacement"
                 and config.neighbourhood == "lattice" and config.time_unit == "epoch")
    nn12 = _Map.of(w12, pos1)  # neurons = image 1's features
    nn21 = _Map.of(w21, pos2)
    t = 0
    stop_reason = "max_epochs"
    epoch = 0
    floors_reached_at = _floor_epoch(config, delta)
    for epoch in range(1, int(config.max_epochs) + 1):
        before = (state1.copy(), state2.copy())
        # NN21 half epoch: image 1's training set into NN21 (neurons = image 2), coupled NN12.
        order = rng.permutation(np.flatnonzero(~occluded1))
        t, stopped = _timed_half_epoch(deadline, cancel, order, attr1, attr2, nn21, ~occluded2,
                                       nn12, ~occluded1, state1, t, epoch, schedules,
                                       gate_columns, flags, use_field)
        if stopped:
            stop_reason = stopped
            break
        occluded1 |= state1 < 0  # occlusion map 1; inactivates NN12 neuron i too
        # NN12 half epoch: image 2's training set into NN12 (neurons = image 1), coupled NN21.
        order = rng.permutation(np.flatnonzero(~occluded2))
        t, stopped = _timed_half_epoch(deadline, cancel, order, attr2, attr1, nn12, ~occluded1,
                                       nn21, ~occluded2, state2, t, epoch, schedules,
                                       gate_columns, flags, use_field)
        if stopped:
            stop_reason = stopped
            break
        occluded2 |= state2 < 0
        state1[occluded1] = -1
        state2[occluded2] = -1
        if _all_confirmed(state1, state2, occluded1, occluded2):
            stop_reason = "converged"
            break
        if epoch >= floors_reached_at and np.array_equal(before[0], state1) \
                and np.array_equal(before[1], state2):
            stop_reason = "stalled"
            break
    return _result(attr1, attr2, state1, state2, occluded1, occluded2, epoch, stop_reason,
                   delta[0], w12, w21)


class _Map(NamedTuple):
    """One SOFM of the pair: weights (N, d), updated in place; lattice (N, 2) px; its lattice
    grid; its fields by rho (see _field); storage for its gates; an empty gate."""

    weights: np.ndarray
    lattice: np.ndarray
    grid: tuple
    fields: dict
    gate_arrays: tuple
    no_gate: tuple

    @classmethod
    def of(cls, weights: np.ndarray, lattice: np.ndarray) -> "_Map":
        return cls(weights, lattice, _lattice_grid(lattice), {}, _gate_arrays(len(weights)),
                   _empty_gate(len(weights)))


def _field(lattice: np.ndarray, active: np.ndarray, rho: float, moving_columns, enabled: bool,
           cache: dict | None = None):
    """The field of one map for a kernel call at neighbourhood width rho (see above), or an
    empty one: used when enabled and cheaper, i.e. when the 4-rho disc would hold more active
    neurons (at their mean density) than the field's nodes per event / _NEIGHBOUR_COST_IN_NODES.
    A baked field is all zeros again, so ``cache`` (one per map and run) keeps one per rho.
    """
    nodes_per_event = (2 * _FIELD_REACH + 1) ** 2 // _NEIGHBOUR_COST_IN_NODES
    live = int(np.count_nonzero(active))
    cheaper = enabled and live > nodes_per_event
    spacing = rho / _FIELD_NODES_PER_RHO
    extent = lattice.max(axis=0) - lattice.min(axis=0)
    if cheaper:  # the area is the whole lattice's bounding box: a cost estimate
        area = float(np.prod(extent + 1.0))
        cheaper = live * min(1.0, np.pi * 16.0 * rho * rho / area) > nodes_per_event
    # The field's memory stays O(N) (a lattice along a line can be long and thin):
    cheaper = cheaper and np.prod(extent / spacing + 7.0) <= _FIELD_NODES_PER_NEURON * live + 4096
    if not cheaper:
        return (np.zeros(3), np.zeros(2, np.int64), np.zeros((1, 1)), np.zeros(1),
                np.zeros(1, np.int64), np.zeros((1, 4)), np.zeros((1, 4)), moving_columns,
                np.zeros(1), np.zeros(1))
    cache = {} if cache is None else cache
    key = rho
    if key not in cache:
        origin = lattice.min(axis=0) - 3 * spacing  # stencils stay inside the grid
        shape = ((lattice.max(axis=0) - origin) / spacing).astype(np.int64) + 4
        cell = (lattice - origin) / spacing
        first = cell.astype(np.int64) - 1
        frac = cell - (first + 1)
        cache[key] = (np.array([origin[0], origin[1], 1.0 / spacing]), shape,
                      np.zeros((len(moving_columns), shape[0] * shape[1])), np.zeros(1),
                      first[:, 1] * shape[0] + first[:, 0],
                      _catmull_rom(frac[:, 0]), _catmull_rom(frac[:, 1]), moving_columns,
                      np.zeros(shape[0]), np.zeros(shape[1]))
    return cache[key]


def _catmull_rom(t: np.ndarray) -> np.ndarray:
    """(N, 4) Catmull-Rom weights of the nodes at -1, 0, 1, 2 for offsets t in [0, 1)."""
    t2, t3 = t * t, t * t * t
    return 0.5 * np.stack([-t + 2 * t2 - t3, 2 - 5 * t2 + 3 * t3, t + 4 * t2 - 3 * t3,
                           -t2 + t3], axis=1)


def _timed_half_epoch(deadline, cancel, order, inputs, twin_inputs, trained: _Map, active,
                      twin: _Map, twin_active, state, t, epoch, schedules, gate_columns, flags,
                      use_field) -> tuple[int, str | None]:
    """One half epoch in blocks of presentations, checking ``deadline`` and ``cancel``
    before each block.

    Returns (t, None) when finished, (t, "deadline") or (t, "cancelled") when stopped.
    Without a deadline this is one kernel call per block with t
    carried over, which presents the same inputs in the same order as a single call (each
    block rebuilds the gate, which only changes which neurons are visited, not the winner; a
    field is baked at the end of each block, which changes the weights by rounding only).
    """
    visits = len(trained.weights)
    if gate_columns is not None and not flags["on_weights"]:
        visits = min(visits, _GATED_VISITS_PER_PRESENTATION)
    block = max(1, _NEURON_VISITS_PER_CALL // max(visits, 1))
    r0, r1, d0, d1 = schedules[2:]
    for start in range(0, len(order), block):
        if deadline is not None and time.perf_counter() > deadline:
            return t, "deadline"
        if cancel is not None and cancel():
            return t, "cancelled"
        clock = t + 1 if flags["per_presentation"] else epoch
        gate = _gate(trained.weights, active, gate_columns,
                     _schedule(d0, d1, clock, flags["inverse"]), trained.gate_arrays)
        rho = _schedule(r0, r1, clock, flags["inverse"])
        fields = [_field(m.lattice, a, rho, flags["moving_columns"], use_field, m.fields)
                  for m, a in ((trained, active), (twin, twin_active))]
        t = _half_epoch(order[start:start + block], inputs, twin_inputs, trained.weights,
                        trained.lattice, active, trained.grid, gate, fields[0], twin.weights,
                        twin.lattice, twin_active, twin.grid, twin.no_gate, fields[1], state, t,
                        epoch, *schedules, **flags)
    return t, None


def _floor_epoch(config: DacConfig, delta) -> float:
    """First epoch from which delta stays at its floor (inf if stalling is not checked, or if
    t counts presentations)."""
    if not config.stop_when_stalled or config.time_unit != "epoch":
        return np.inf
    if config.schedule == "constant":
        return 1
    return np.ceil(delta[0] / delta[1]) if delta[1] < delta[0] else 1


def _all_confirmed(state1, state2, occluded1, occluded2) -> bool:
    """Stop criterion: every non-occluded feature's winner points back to it, in both maps."""
    live1 = np.flatnonzero(~occluded1)
    live2 = np.flatnonzero(~occluded2)
    j = state1[live1]
    i = state2[live2]
    ok1 = np.all(j >= 0) and np.all(~occluded2[j]) and np.all(state2[j] == live1)
    ok2 = np.all(i >= 0) and np.all(~occluded1[i]) and np.all(state1[i] == live2)
    return bool(ok1 and ok2)


def _result(attr1, attr2, state1, state2, occluded1, occluded2, epochs, stop_reason, delta,
            weights1, weights2):
    i = np.flatnonzero(state1 >= 0)
    j = state1[i]
    mutual = (state2[j] == i) & ~occluded2[j]
    pairs = np.stack([i[mutual], j[mutual]], axis=1).astype(np.int64)
    distances = np.linalg.norm(attr1[pairs[:, 0]] - attr2[pairs[:, 1]], axis=1)
    return DacResult(pairs, occluded1.copy(), occluded2.copy(), state1.copy(), state2.copy(),
                     distances, int(epochs), stop_reason == "converged", stop_reason,
                     float(delta), weights1, weights2)
