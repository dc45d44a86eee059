"""Running DAC's kernels from Python: a run's shared settings (:class:`Training`), each map's
storage (:class:`MapStorage`), and a half epoch in blocks of presentations with the deadline
and the cancel request checked between blocks (:func:`timed_half_epoch`).
:func:`dac_ros.dac.match` drives the epochs with these.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Literal, NamedTuple

import numpy as np
from numba import njit

from . import som
from .som import borrowed
from .som_state import (
    Field,
    Gate,
    GateArrays,
    LatticeGrid,
    LearningRule,
    MapState,
    Schedules,
    displacement_field,
    empty_gate,
    filled_gate,
    lattice_grid,
)

#: Neuron visits per call of the half-epoch kernel (presentations x neurons visited by one):
#: between calls ``match`` checks its deadline, so one call takes a few ms whatever N is.
NEURON_VISITS_PER_CALL = 2**18
#: Neurons one presentation visits when the gate and the lattice grid (or the field) bound it.
GATED_VISITS_PER_PRESENTATION = 256


class MapStorage(NamedTuple):
    """One SOFM of the pair: weights (N, d), updated in place; lattice (N, 2) px; its lattice
    grid; its displacement fields by rho; storage for its gates; an empty gate.
    """

    weights: np.ndarray
    lattice: np.ndarray
    grid: LatticeGrid
    fields: dict
    gate_arrays: GateArrays
    no_gate: Gate

    @classmethod
    def of(cls, weights: np.ndarray, lattice: np.ndarray) -> MapStorage:
        """A map on ``lattice`` (N, 2) px with ``weights`` (N, d), which it updates in place."""
        return cls(
            weights,
            lattice,
            lattice_grid(lattice),
            {},
            GateArrays.of(len(weights)),
            empty_gate(len(weights)),
        )


class Training(NamedTuple):
    """What every half epoch of one run shares: the schedules, the learning rule, the gate's
    columns (None: no gate), whether broad neighbourhoods may use a field, and when to stop
    (made from a run's settings by :func:`dac_ros.dac.match`).
    """

    schedules: Schedules
    rule: LearningRule
    gate_columns: tuple[int, ...] | None
    use_field: bool
    deadline: float | None
    cancel: Callable[[], bool] | None


@njit(cache=True, nogil=True)
def borrowed_map(state: MapState) -> MapState:  # pragma: no cover
    """``state`` with every array :func:`dac_ros.kernels.som.borrowed`."""
    weights, lattice, active, grid, gate, field = state
    return MapState(
        borrowed(weights),
        borrowed(lattice),
        borrowed(active),
        LatticeGrid(
            borrowed(grid.geometry),
            borrowed(grid.counts),
            borrowed(grid.start),
            borrowed(grid.members),
        ),
        Gate(
            borrowed(gate.geometry),
            borrowed(gate.columns),
            borrowed(gate.counts),
            borrowed(gate.head),
            borrowed(gate.following),
            borrowed(gate.preceding),
            borrowed(gate.cell_of),
        ),
        Field(
            borrowed(field.geometry),
            borrowed(field.counts),
            borrowed(field.values),
            borrowed(field.bound),
            borrowed(field.first_node),
            borrowed(field.weights_x),
            borrowed(field.weights_y),
            borrowed(field.moving_columns),
            borrowed(field.scratch_x),
            borrowed(field.scratch_y),
        ),
    )


@njit(cache=True, nogil=True)
def borrowed_half_epoch(
    order, inputs, twin_inputs, trained, twin, state, t, epoch, schedules, rule, scratch
):  # pragma: no cover
    """:func:`dac_ros.kernels.som.half_epoch` on borrowed arrays (no reference counting
    inside; the Python caller holds every array for the call).
    """
    return som.half_epoch(
        borrowed(order),
        borrowed(inputs),
        borrowed(twin_inputs),
        borrowed_map(trained),
        borrowed_map(twin),
        borrowed(state),
        t,
        epoch,
        schedules,
        LearningRule(
            borrowed(rule.moving_columns),
            rule.inverse,
            rule.per_presentation,
            rule.on_weights,
            rule.displacement,
        ),
        som.Scratch(
            borrowed(scratch.step), borrowed(scratch.winner_weight), borrowed(scratch.offset)
        ),
    )


def timed_half_epoch(
    training: Training,
    order,
    inputs,
    twin_inputs,
    trained: MapStorage,
    active,
    twin: MapStorage,
    twin_active,
    state,
    t,
    epoch,
) -> tuple[int, Literal["deadline", "cancelled"] | None]:
    """One half epoch in blocks of presentations, checking the deadline and ``cancel``
    before each block.

    Returns (t, None) when finished, (t, "deadline") or (t, "cancelled") when stopped.
    Without a deadline this is one kernel call per block with t
    carried over, which presents the same inputs in the same order as a single call (each
    block rebuilds the gate, which only changes which neurons are visited, not the winner; a
    field is baked at the end of each block, which changes the weights by rounding only).
    """
    rule, schedules = training.rule, training.schedules
    visits = len(trained.weights)
    if training.gate_columns is not None and not rule.on_weights:
        visits = min(visits, GATED_VISITS_PER_PRESENTATION)
    block = max(1, NEURON_VISITS_PER_CALL // max(visits, 1))
    for start in range(0, len(order), block):
        if training.deadline is not None and time.perf_counter() > training.deadline:
            return t, "deadline"
        if training.cancel is not None and training.cancel():
            return t, "cancelled"
        clock = t + 1 if rule.per_presentation else epoch
        delta = som.schedule(schedules.delta0, schedules.delta1, clock, rule.inverse)
        rho = som.schedule(schedules.rho0, schedules.rho1, clock, rule.inverse)
        gate = filled_gate(
            trained.weights, active, training.gate_columns, delta, trained.gate_arrays
        )
        trained_state, twin_state = (
            MapState(
                m.weights,
                m.lattice,
                a,
                m.grid,
                g,
                displacement_field(
                    m.lattice, a, rho, rule.moving_columns, training.use_field, m.fields
                ),
            )
            for m, a, g in ((trained, active, gate), (twin, twin_active, twin.no_gate))
        )
        d = inputs.shape[1]
        t = borrowed_half_epoch(
            order[start : start + block],
            inputs,
            twin_inputs,
            trained_state,
            twin_state,
            state,
            t,
            epoch,
            schedules,
            rule,
            som.Scratch(np.empty(d), np.empty(d), np.zeros(d)),
        )
    return t, None
