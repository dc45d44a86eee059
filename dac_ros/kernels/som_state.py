"""The state DAC's kernels (:mod:`dac_ros.kernels.som`) work on, and the NumPy code that
builds it.

Every type is a named tuple of NumPy arrays and scalars, which numba passes to the kernels
as a struct: the kernels read ``gate.head`` and ``field.bound[0]``, not positions in a tuple.
A map in a kernel call is a :class:`MapState`; the sec. 3 schedules are :class:`Schedules`;
the readings of eq. (1)-(2) are :class:`LearningRule`.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .som import (
    FIELD_NODES_PER_RHO,
    FIELD_REACH,
    binned_members,
    catmull_rom_stencils,
    column_box,
    gate_fill,
)

EVERY_ROW = np.zeros(0, bool)

#: Gate cells are delta / 2 wide, widened by this factor so that float rounding never puts a
#: neuron within delta of the input more than two cells away.
GATE_CELL_MARGIN = 1.0 + 1e-4
#: A field has at most this many nodes per active neuron (plus 4096), or is not used.
FIELD_NODES_PER_NEURON = 16
#: Measured here (bench/dac_speed.py): moving one neighbour exactly (scattered reads, the gate
#: re-binning) costs about as much as updating this many field nodes (contiguous).
NEIGHBOUR_COST_IN_NODES = 10


class LatticeGrid(NamedTuple):
    """A map's neurons binned by their fixed lattice positions (CSR): cells about two
    neurons each; the neurons of cell ``c = cy * nx + cx`` are
    ``members[start[c]:start[c + 1]]``.
    """

    geometry: np.ndarray  # (3,) float: x0, y0 (px), 1 / cell size (1/px)
    counts: np.ndarray  # (2,) int64: nx, ny
    start: np.ndarray  # (nx * ny + 1,) int64
    members: np.ndarray  # (N,) int64


class Gate(NamedTuple):
    """The trained map's active neurons binned by the current values of two weight columns
    (doubly linked lists per cell). ``columns[0] == -1``: no gate (the winner search scans
    every active neuron).
    """

    geometry: np.ndarray  # (3,) float: origin of column c0, of column c1, 1 / cell size
    columns: np.ndarray  # (2,) int64: c0, c1 (or -1, -1)
    counts: np.ndarray  # (2,) int64: nx, ny
    head: np.ndarray  # (>= nx * ny,) int64: first neuron of each cell, -1 if empty
    following: np.ndarray  # (N,) int64: next neuron in the cell, -1 at the end
    preceding: np.ndarray  # (N,) int64
    cell_of: np.ndarray  # (N,) int64: the neuron's cell, -1 if not binned


class Field(NamedTuple):
    """The displacement field of broad neighbourhoods (see :mod:`dac_ros.kernels.som`): per
    moving column, values on a grid of rho / 2 spacing, read at a neuron with Catmull-Rom
    weights. ``counts == [0, 0]``: no field (every move exact).
    """

    geometry: np.ndarray  # (3,) float: x0, y0 (px), 1 / spacing (1/px)
    counts: np.ndarray  # (2,) int64: nx, ny nodes
    values: np.ndarray  # (n_moving, nx * ny) float
    bound: np.ndarray  # (1,) float: >= every |value|
    first_node: np.ndarray  # (N,) int64: the first of the 4 x 4 nodes around each neuron
    weights_x: np.ndarray  # (N, 4) float: their Catmull-Rom weights along x
    weights_y: np.ndarray  # (N, 4) float: along y
    moving_columns: np.ndarray  # (n_moving,) int64
    scratch_x: np.ndarray  # (nx,) float: one event's samples along x
    scratch_y: np.ndarray  # (ny,) float


class MapState(NamedTuple):
    """One map of the pair in a kernel call. ``weights`` (N, d) are updated in place."""

    weights: np.ndarray  # (N, d) float
    lattice: np.ndarray  # (N, 2) float, px
    active: np.ndarray  # (N,) bool
    grid: LatticeGrid
    gate: Gate
    field: Field


class Schedules(NamedTuple):
    """Initial values and floors of alpha, rho (px) and delta (attribute units), sec. 3."""

    alpha0: float
    alpha1: float
    rho0: float
    rho1: float
    delta0: float
    delta1: float


class LearningRule(NamedTuple):
    """The readings of eq. (1)-(2) (see :class:`dac_ros.dac.DacConfig`)."""

    moving_columns: np.ndarray  # (n_moving,) int64: the columns neighbours move in
    inverse: bool  # schedule "inverse" (else constant)
    per_presentation: bool  # t counts presentations (else epochs)
    on_weights: bool  # eq. (2)'s distance between weights (else lattice positions)
    displacement: bool  # neighbours follow the winner's step (else eq. 1 as printed)


def lattice_grid(lattice: np.ndarray) -> LatticeGrid:
    """The lattice grid of one map: cells holding about two neurons each."""
    low0, low1, high0, high1 = column_box(lattice, 0, 1, EVERY_ROW)
    extent = np.array([high0 - low0, high1 - low1])
    size = max(float(np.sqrt(2.0 * (extent[0] + 1.0) * (extent[1] + 1.0) / len(lattice))), 1e-6)
    shape = (extent / size).astype(np.int64) + 1
    start, members = binned_members(lattice, low0, low1, size, shape[0], shape[1])
    return LatticeGrid(np.array([low0, low1, 1.0 / size]), shape, start, members)


class GateArrays(NamedTuple):
    """Storage for the gates of a map of n neurons, reused from call to call."""

    head: np.ndarray  # (16 n + 16,) int64: for up to that many cells
    following: np.ndarray  # (n,) int64
    preceding: np.ndarray  # (n,) int64
    cell_of: np.ndarray  # (n,) int64

    @classmethod
    def of(cls, n: int) -> GateArrays:
        """Storage for a map of ``n`` neurons, every entry -1 (empty)."""
        return cls(
            np.full(16 * n + 16, -1, np.int64),
            np.full(n, -1, np.int64),
            np.full(n, -1, np.int64),
            np.full(n, -1, np.int64),
        )


def empty_gate(n: int) -> Gate:
    """A gate that gates nothing (full scan); its arrays are sized for n neurons."""
    return Gate(
        np.zeros(3),
        np.array([-1, -1], np.int64),
        np.array([1, 1], np.int64),
        np.full(1, -1, np.int64),
        np.full(n, -1, np.int64),
        np.full(n, -1, np.int64),
        np.full(n, -1, np.int64),
    )


def filled_gate(
    weights: np.ndarray, active: np.ndarray, columns, delta: float, arrays: GateArrays | None = None
) -> Gate:
    """A gate on ``columns`` (two) holding the active neurons, cells delta / 2 wide (fewer,
    wider cells when that would make more than 16 per active neuron); an empty gate without
    columns.
    """
    if columns is None or len(columns) != 2 or not active.any():
        return empty_gate(len(weights))
    low0, low1, high0, high1 = column_box(weights, columns[0], columns[1], active)
    low = np.array([low0, low1])
    extent = np.array([high0, high1]) - low
    arrays = arrays or GateArrays.of(len(weights))
    limit = min(16 * int(active.sum()) + 16, len(arrays.head))
    size, (nx, ny) = gate_cells(extent, delta / 2.0 * GATE_CELL_MARGIN, limit)
    gate = Gate(
        np.array([low[0], low[1], 1.0 / size]),
        np.array([columns[0], columns[1]], np.int64),
        np.array([nx, ny], np.int64),
        arrays.head[: nx * ny],
        arrays.following,
        arrays.preceding,
        arrays.cell_of,
    )
    gate_fill(gate, weights, active)
    return gate


def gate_cells(extent: np.ndarray, size: float, limit: int) -> tuple[float, tuple[int, int]]:
    """Cell size and cell counts (nx, ny) of a gate over ``extent`` (2,), with ``nx * ny <=
    limit`` whatever the extent (one axis of zero extent, a huge one, rounding).

    Cells are ``size`` wide unless ``floor(extent / size) + 1`` cells per axis would make
    more than ``limit``; then they are widened by ``sqrt(cells / limit)``, and if that is not
    enough (the ``+ 1`` per axis: one axis of small extent) to the smallest width s for which
    ``(e0 / s + 1) (e1 / s + 1) <= limit``. The counts are finally clamped so that the product
    never exceeds ``limit``: the kernels clamp every index into the last cell, so a clamped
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
            size = max(
                size, ((e0 + e1) + np.sqrt((e0 + e1) ** 2 + 4.0 * e0 * e1 * room)) / (2.0 * room)
            )
            counts = np.floor(extent / size) + 1
    nx = int(min(counts[0], limit)) if np.isfinite(counts[0]) else limit
    ny = int(min(counts[1], limit // nx)) if np.isfinite(counts[1]) else limit // nx
    return size, (max(nx, 1), max(ny, 1))


def no_field(moving_columns: np.ndarray) -> Field:
    """The empty field (every move exact)."""
    return Field(
        np.zeros(3),
        np.zeros(2, np.int64),
        np.zeros((1, 1)),
        np.zeros(1),
        np.zeros(1, np.int64),
        np.zeros((1, 4)),
        np.zeros((1, 4)),
        moving_columns,
        np.zeros(1),
        np.zeros(1),
    )


def displacement_field(
    lattice: np.ndarray,
    active: np.ndarray,
    rho: float,
    moving_columns: np.ndarray,
    enabled: bool,
    cache: dict | None = None,
) -> Field:
    """The field of one map for a kernel call at neighbourhood width rho, or an empty one.

    A field is used when enabled and cheaper, i.e. when the 4-rho disc would hold more active
    neurons (at their mean density) than the field's nodes per event /
    NEIGHBOUR_COST_IN_NODES. A baked field is all zeros again, so ``cache`` (one per map and
    run) keeps one per rho.
    """
    nodes_per_event = (2 * FIELD_REACH + 1) ** 2 // NEIGHBOUR_COST_IN_NODES
    live = int(np.count_nonzero(active))
    cheaper = enabled and live > nodes_per_event
    spacing = rho / FIELD_NODES_PER_RHO
    cache = {} if cache is None else cache
    if "box" not in cache:  # the lattice is fixed: its box is computed once per map
        low0, low1, high0, high1 = column_box(lattice, 0, 1, EVERY_ROW)
        cache["box"] = (np.array([low0, low1]), np.array([high0, high1]))
    low, high = cache["box"]
    extent = high - low
    if cheaper:  # the area is the whole lattice's bounding box: a cost estimate
        area = float(np.prod(extent + 1.0))
        cheaper = live * min(1.0, np.pi * 16.0 * rho * rho / area) > nodes_per_event
    # The field's memory stays O(N) (a lattice along a line can be long and thin):
    cheaper = cheaper and np.prod(extent / spacing + 7.0) <= FIELD_NODES_PER_NEURON * live + 4096
    if not cheaper:
        return no_field(moving_columns)
    if rho not in cache:
        origin = low - 3 * spacing  # stencils stay inside the grid
        shape = ((high - origin) / spacing).astype(np.int64) + 4
        first_node, weights_x, weights_y = catmull_rom_stencils(
            lattice, origin[0], origin[1], spacing, shape[0]
        )
        cache[rho] = Field(
            np.array([origin[0], origin[1], 1.0 / spacing]),
            shape,
            np.zeros((len(moving_columns), shape[0] * shape[1])),
            np.zeros(1),
            first_node,
            weights_x,
            weights_y,
            moving_columns,
            np.zeros(shape[0]),
            np.zeros(shape[1]),
        )
    return cache[rho]
