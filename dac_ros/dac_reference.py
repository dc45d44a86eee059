"""A plain-NumPy reference of one DAC run: the readable specification the kernels are tested
against (``test/test_dac_reference.py``), not used by the pipeline.

It follows Cirrincione & Cirrincione (2007), sec. 2, one input presentation at a time, with
whole-array operations and no speed tricks: the winner is the arg-min over all active neurons
of the squared distance, accepted when it is at most delta^2 (ties: the lowest index); the
neighbourhood gain is ``alpha * exp(-|r_m - r_win|^2 / (2 rho^2))``, zero beyond 4 rho, for
every active neuron (the Gaussian from :func:`dac_ros.dac.neighbourhood_gain`, the kernels'
tabulated exp, itself tested against ``np.exp``); the coupled update, the occlusions between
half epochs, the stop test and the stall rule are those documented in :mod:`dac_ros.dac`. It
draws the presentation orders from the same seeded generator in the same sequence, so for the
same inputs and
:class:`~dac_ros.dac.DacConfig` it must give the same states, matches and final weights as
:func:`dac_ros.dac.match` with ``neighbourhood_field=False``. Cost: O(N^2 d) per epoch.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import NamedTuple

import numpy as np
from numpy.typing import ArrayLike

from .dac import DacConfig, delta_heuristic, neighbourhood_gain

__all__ = ["ReferenceResult", "reference_match"]


@dataclass(frozen=True)
class ReferenceResult:
    """States, occlusions, matches and final weights of one reference run (as in DacResult)."""

    matches: np.ndarray  # (M, 2) int64, sorted by i
    state1: np.ndarray  # (N1,) int64, -1 if occluded
    state2: np.ndarray  # (N2,) int64
    occluded1: np.ndarray  # (N1,) bool
    occluded2: np.ndarray  # (N2,) bool
    weights1: np.ndarray  # (N1, d): NN12's neurons (image 1's features)
    weights2: np.ndarray  # (N2, d): NN21's neurons
    epochs: int
    stop_reason: str


def _schedule(v0: float, v1: float, t: float, inverse: bool) -> float:
    return max(v0 / max(t, 1.0), v1) if inverse else v0


def _learn(
    weights: np.ndarray,
    lattice: np.ndarray,
    active: np.ndarray,
    winner: int,
    x: np.ndarray,
    alpha: float,
    rho: float,
    config: DacConfig,
    moving: np.ndarray,
) -> None:
    """Eq. (1)-(2) for one winner: every active neuron within 4 rho of it moves; neighbours
    only in the ``moving`` columns; all from the weights as they were before this update.
    """
    if config.neighbourhood == "weights":
        dist2 = ((weights - weights[winner]) ** 2).sum(axis=1)
    else:
        dist2 = ((lattice - lattice[winner]) ** 2).sum(axis=1)
    gain = np.where(active, alpha * neighbourhood_gain(dist2, rho), 0.0)
    if config.update == "displacement":
        change = gain[:, None] * (x - weights[winner])[None, :]
    else:
        change = gain[:, None] * (x[None, :] - weights)
    change[:, ~moving] = 0.0
    change[winner] = alpha * (x - weights[winner])
    weights += change


class _Map(NamedTuple):
    """One map of the pair: weights (N, d), updated in place; lattice (N, 2) px; active (N,)."""

    weights: np.ndarray
    lattice: np.ndarray
    active: np.ndarray


def _half_epoch(
    order: np.ndarray,
    inputs: np.ndarray,
    twin_inputs: np.ndarray,
    trained: _Map,
    twin: _Map,
    state: np.ndarray,
    t: int,
    epoch: int,
    config: DacConfig,
    delta: tuple[float, float],
    moving: np.ndarray,
) -> int:
    """``inputs[order]`` presented to ``trained``, with the coupled learning in ``twin``."""
    weights, lattice, active = trained
    twin_weights, twin_lattice, twin_active = twin
    for i in order:
        t += 1
        clock = t if config.time_unit == "presentation" else epoch
        inverse = config.schedule == "inverse"
        alpha = _schedule(config.alpha[0], config.alpha[1], clock, inverse)
        rho = _schedule(config.rho[0], config.rho[1], clock, inverse)
        radius = _schedule(delta[0], delta[1], clock, inverse)
        dist2 = np.where(active, ((weights - inputs[i]) ** 2).sum(axis=1), np.inf)
        winner = int(np.argmin(dist2))
        if not dist2[winner] <= radius * radius:
            state[i] = -1
            continue
        state[i] = winner
        _learn(weights, lattice, active, winner, inputs[i], alpha, rho, config, moving)
        if ((twin_weights[i] - twin_inputs[winner]) ** 2).sum() <= radius * radius:
            _learn(
                twin_weights,
                twin_lattice,
                twin_active,
                i,
                twin_inputs[winner],
                alpha,
                rho,
                config,
                moving,
            )
    return t


def reference_match(
    pos1: ArrayLike,
    attr1: ArrayLike,
    pos2: ArrayLike,
    attr2: ArrayLike,
    config: DacConfig | None = None,
) -> ReferenceResult:
    """One DAC run, as :func:`dac_ros.dac.match` (same arguments, no validation, no deadline).

    Shapes: ``pos1`` (N1, 2) px, ``attr1`` (N1, d), ``pos2`` (N2, 2), ``attr2`` (N2, d).
    """
    config = config or DacConfig()
    pos1, pos2 = np.asarray(pos1, float), np.asarray(pos2, float)
    attr1, attr2 = np.asarray(attr1, float), np.asarray(attr2, float)
    delta = config.delta
    if delta is None:
        value = delta_heuristic(attr1, attr2, config.delta_factor, seed=config.seed)
        delta = (value, value)
    n1, n2 = len(attr1), len(attr2)
    moving = np.ones(attr1.shape[1], bool)
    if config.spatial_columns is not None:
        moving[:] = False
        moving[list(config.spatial_columns)] = True
    rng = np.random.default_rng(config.seed)
    weights1, weights2 = attr1.copy(), attr2.copy()
    occluded1, occluded2 = np.zeros(n1, bool), np.zeros(n2, bool)
    state1, state2 = np.full(n1, -1, np.int64), np.full(n2, -1, np.int64)
    floor_epoch = _stall_floor(config, delta)
    t, epoch, stop_reason = 0, 0, "max_epochs"
    for epoch in range(1, config.max_epochs + 1):
        before1, before2 = state1.copy(), state2.copy()
        # NN21 learns image 1's vectors (coupled NN12), then NN12 learns image 2's.
        order = rng.permutation(np.flatnonzero(~occluded1))
        nn21, nn12 = _Map(weights2, pos2, ~occluded2), _Map(weights1, pos1, ~occluded1)
        t = _half_epoch(order, attr1, attr2, nn21, nn12, state1, t, epoch, config, delta, moving)
        occluded1 |= state1 < 0
        order = rng.permutation(np.flatnonzero(~occluded2))
        nn12, nn21 = _Map(weights1, pos1, ~occluded1), _Map(weights2, pos2, ~occluded2)
        t = _half_epoch(order, attr2, attr1, nn12, nn21, state2, t, epoch, config, delta, moving)
        occluded2 |= state2 < 0
        state1[occluded1] = -1
        state2[occluded2] = -1
        if _confirmed(state1, state2, occluded1, occluded2):
            stop_reason = "converged"
            break
        if (
            epoch >= floor_epoch
            and np.array_equal(before1, state1)
            and np.array_equal(before2, state2)
        ):
            stop_reason = "stalled"
            break
    pairs = [
        (i, state1[i])
        for i in range(n1)
        if state1[i] >= 0 and state2[state1[i]] == i and not occluded2[state1[i]]
    ]
    matches = np.array(pairs, np.int64).reshape(-1, 2)
    return ReferenceResult(
        matches, state1, state2, occluded1, occluded2, weights1, weights2, epoch, stop_reason
    )


def _stall_floor(config: DacConfig, delta: tuple[float, float]) -> float:
    """The first epoch after which an epoch that changes no state stops the run (with
    ``stop_when_stalled`` and epochs as the time unit; else never): once delta has reached
    its final value, 1 for a constant or growing one, else ceil(delta_0 / delta_1).
    """
    if not (config.stop_when_stalled and config.time_unit == "epoch"):
        return np.inf
    if config.schedule == "constant" or delta[1] >= delta[0]:
        return 1
    return float(np.ceil(delta[0] / delta[1]))


def _confirmed(
    state1: np.ndarray, state2: np.ndarray, occluded1: np.ndarray, occluded2: np.ndarray
) -> bool:
    """The paper's stop test: every non-occluded input of each image has a winner whose own
    winner in the other map is that input (the two maps agree on every match).
    """
    live1, live2 = np.flatnonzero(~occluded1), np.flatnonzero(~occluded2)
    return all(state2[state1[i]] == i and not occluded2[state1[i]] for i in live1) and all(
        not occluded1[state2[j]] and state1[state2[j]] == j for j in live2
    )
