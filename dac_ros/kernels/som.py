"""DAC's compiled kernels: the winner search, the eq. (1)-(2) updates, the coupled half epoch.

The state they take is defined in :mod:`dac_ros.kernels.som_state` (named tuples: a map's
``MapState`` with its ``LatticeGrid``, ``Gate`` and ``Field``; ``Schedules``;
``LearningRule``); :mod:`dac_ros.dac` builds it and calls :func:`half_epoch` through
:func:`dac_ros.kernels.som_driver.borrowed_half_epoch`, which hands it every array
:func:`borrowed` (without a reference count). The kernels unpack a named tuple once, at the
top, rather than read its fields inside loops or branches: every field read of an owned array
takes a reference, an atomic increment and decrement that numba prunes only within one basic
block (reading them in the loops made DAC 10-20 % slower; the unpacking in the inlined
helpers, with owned arrays, was still 45 % of the half epoch's time).

A presentation costs O(neighbourhood), not O(N), through two uniform grids:

* The *gate* bins the trained map's active neurons by the current values of two weight
  columns (``DacConfig.spatial_columns`` when it names two: the coordinate columns). The
  squared distance in two columns is a lower bound of the full one, so a neuron outside the
  cells within delta of the input in those columns cannot lie in the delta-sphere: searching
  those cells finds the full scan's winner (ties go to the lowest index in both). A neuron is
  re-binned when an update moves it across a cell border. Without two such columns the
  winner search scans every active neuron.
* The *lattice grid* bins each map's neurons by their fixed lattice positions (CSR arrays),
  so the neighbourhood update visits only the cells within the 4-rho cutoff. Each neuron's
  update depends on its own weights and the winner's (read before any update), so the visit
  order does not change the result.

The displacement field of broad neighbourhoods: while rho is large, every presentation moves
most neurons: with the displacement update a neighbour m moves by alpha G(r_m - r_win) step in
the moving columns, a smooth function of its lattice position. Such epochs accumulate these
moves as a field sampled on a grid of rho / 2 spacing over the lattice (each event adds the
Gaussian's samples within 3 rho, cut off per axis: 13 x 13 nodes, whatever N), and read it at
a neuron with bicubic Catmull-Rom interpolation. The interpolated Gaussian differs from the
exact one by at most 0.0077 (at any offset) and the cut-off at 3 rho drops at most G(3 rho) =
0.011: each neighbour's move is within 1.2 % of alpha |step| of eq. (1)'s (1.13 % is the worst
seen in 40 random events of 4000 neurons; test_dac.py asserts the bound). The winner's own
move is exact (its stored weights take the update minus what the field gives it). The field is
added into the stored weights (baked) at the end of every kernel call, and sooner when its
largest value could move a neuron across a gate cell.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np
from numba import njit, types
from numba.core.extending import intrinsic, overload
from numba.np.arrayobj import make_array, populate_array


def borrowed(array):
    """The same array (data, shape, strides) without its reference count: meminfo NULL, which
    the runtime's incref and decref skip (in Python, without the JIT: the array itself).

    Every array taken out of a named tuple, or made a view, inside a loop or branch costs an
    atomic increment and decrement that numba's pruning does not remove: measured (perf), 45 %
    of the half epoch's time went into them. The kernel entry borrows every array of its state
    once (:func:`dac_ros.kernels.som_driver.borrowed_half_epoch`); its caller keeps the arrays
    alive for the call, and nothing borrowed is returned or stored.
    """
    return array


@intrinsic
def _view_without_meminfo(typingctx, array):
    if not isinstance(array, types.Array):
        return None

    def codegen(context, builder, signature, args):
        source = make_array(signature.args[0])(context, builder, args[0])
        view = make_array(signature.return_type)(context, builder)
        populate_array(
            view,
            data=source.data,
            shape=source.shape,
            strides=source.strides,
            itemsize=source.itemsize,
            meminfo=None,
        )
        return view._getvalue()

    return array(array), codegen


@overload(borrowed, jit_options={"cache": True})
def _borrowed_compiled(array):
    if isinstance(array, types.Array):
        return lambda array: _view_without_meminfo(array)
    return None


class Scratch(NamedTuple):
    """Work vectors of length d for one kernel call; ``offset`` is zero between uses."""

    step: np.ndarray
    winner_weight: np.ndarray
    offset: np.ndarray


#: exp(-u) for u in [0, 8] (the 4-rho cutoff), linearly interpolated: relative error < 2e-7,
#: a third of the cost of exp() in the neighbourhood loop.
EXP_STEPS_PER_UNIT = 1024
EXP_TABLE = np.exp(-np.arange(8 * EXP_STEPS_PER_UNIT + 2) / EXP_STEPS_PER_UNIT)
#: Field spacing = rho / this.
FIELD_NODES_PER_RHO = 2
#: Upper bound of the sum of |Catmull-Rom weights| over a 4 x 4 stencil (1.25 per axis).
CATMULL_ROM_GAIN = 1.5625
#: Nodes each side of the winner's that an event updates: those within 3 rho (the others stay
#: zero: the sampled Gaussian is cut off there, per axis).
FIELD_REACH = 3 * FIELD_NODES_PER_RHO


@njit(cache=True, nogil=True)
def schedule(v0, v1, t, inverse):  # pragma: no cover
    """Sec. 3's schedule at iteration t: ``max(v0 / t, v1)`` if inverse, else ``v0``."""
    if not inverse:
        return v0
    return max(v0 / max(t, 1.0), v1)


@njit(cache=True, nogil=True)
def pair_distance_moments(x, sample_i, sample_j):  # pragma: no cover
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


@njit(cache=True, nogil=True, inline="always")
def cell(value, origin, inverse_size, count):  # pragma: no cover
    """Index of the grid cell holding ``value`` along one axis, clamped to [0, count - 1].

    The clamp is done in floating point, before the conversion to int, so that a value far
    outside the grid cannot overflow it (truncation equals floor here: negative positions
    clamp to 0 either way).
    """
    position = (value - origin) * inverse_size
    if position >= count - 1:  # also catches +inf
        return count - 1
    if not position > 0.0:  # also catches NaN
        return 0
    return int(position)


@njit(cache=True, nogil=True, inline="always")
def reach(distance, inverse_size, count):  # pragma: no cover
    """Cells to search each side of a cell to cover ``distance``: ``ceil(distance / size)``,
    at most ``count`` (every cell), computed in floating point before the int.
    """
    cells = np.ceil(distance * inverse_size + 1e-6)
    return int(cells) if cells < count else count


@njit(cache=True, nogil=True, inline="always")
def gaussian(dist2, inverse):  # pragma: no cover
    """``exp(-dist2 * inverse)`` for ``dist2 * inverse`` in [0, 8], from the table.

    Every caller cuts off at ``dist2 <= 16 rho^2`` with ``inverse = 1 / (2 rho^2)`` (or
    tighter), so u <= 8 * steps up to rounding and j + 1 <= 8 * steps + 1, the table's last
    index.
    """
    u = dist2 * inverse * EXP_STEPS_PER_UNIT
    j = int(u)
    return EXP_TABLE[j] + (u - j) * (EXP_TABLE[j + 1] - EXP_TABLE[j])


@njit(cache=True, nogil=True, inline="always")
def gate_rebin(gate, weights, m):  # pragma: no cover
    """Move neuron m to the gate cell of its current weights (no-op without a gate)."""
    geometry, columns, counts, head, following, preceding, cell_of = gate
    if columns[0] < 0:
        return
    new = cell(weights[m, columns[1]], geometry[1], geometry[2], counts[1]) * counts[0] + cell(
        weights[m, columns[0]], geometry[0], geometry[2], counts[0]
    )
    old = cell_of[m]
    if new == old:
        return
    if old >= 0:  # unlink
        if preceding[m] >= 0:
            following[preceding[m]] = following[m]
        else:
            head[old] = following[m]
        if following[m] >= 0:
            preceding[following[m]] = preceding[m]
    link_at_head(head, following, preceding, cell_of, m, new)


@njit(cache=True, nogil=True, inline="always")
def link_at_head(head, following, preceding, cell_of, m, cell_index):  # pragma: no cover
    """Put neuron m (in no list) first in the list of gate cell ``cell_index``."""
    first = head[cell_index]
    following[m] = first
    preceding[m] = -1
    if first >= 0:
        preceding[first] = m
    head[cell_index] = m
    cell_of[m] = cell_index


@njit(cache=True, nogil=True)
def gate_fill(gate, weights, active):  # pragma: no cover
    """Bin every active neuron (the gate's arrays are reset first): each at the head of its
    cell's list, in index order, as :func:`gate_rebin` would link them one by one.
    """
    geometry, columns, counts, head, following, preceding, cell_of = gate
    head[:] = -1
    cell_of[:] = -1
    if columns[0] < 0:
        return
    for m in range(weights.shape[0]):
        if active[m]:
            cx = cell(weights[m, columns[0]], geometry[0], geometry[2], counts[0])
            cy = cell(weights[m, columns[1]], geometry[1], geometry[2], counts[1])
            link_at_head(head, following, preceding, cell_of, m, cy * counts[0] + cx)


@njit(cache=True, nogil=True)
def column_box(values, c0, c1, active):  # pragma: no cover
    """(low0, low1, high0, high1): the range of columns c0, c1 of ``values`` over the rows
    where ``active`` (every row if ``active`` is empty); NaN if no row counts.
    """
    low0 = low1 = np.inf
    high0 = high1 = -np.inf
    every = active.shape[0] == 0
    for m in range(values.shape[0]):
        if every or active[m]:
            v0, v1 = values[m, c0], values[m, c1]
            low0, high0 = min(low0, v0), max(high0, v0)
            low1, high1 = min(low1, v1), max(high1, v1)
    if low0 > high0:
        return np.nan, np.nan, np.nan, np.nan
    return low0, low1, high0, high1


@njit(cache=True, nogil=True)
def binned_members(lattice, low0, low1, size, nx, ny):  # pragma: no cover
    """The CSR arrays (start (nx ny + 1,), members (N,)) of points binned into cells
    ``size`` wide from (low0, low1), clamped to the last cell: a counting sort, members of a
    cell in index order (what a stable argsort of the cell numbers gives).
    """
    n = lattice.shape[0]
    cell_of = np.empty(n, np.int64)
    start = np.zeros(nx * ny + 1, np.int64)
    for m in range(n):
        cx = min(int((lattice[m, 0] - low0) / size), nx - 1)
        cy = min(int((lattice[m, 1] - low1) / size), ny - 1)
        cell_of[m] = cy * nx + cx
        start[cell_of[m] + 1] += 1
    for c in range(nx * ny):
        start[c + 1] += start[c]
    filled = start[:-1].copy()
    members = np.empty(n, np.int64)
    for m in range(n):
        members[filled[cell_of[m]]] = m
        filled[cell_of[m]] += 1
    return start, members


@njit(cache=True, nogil=True)
def catmull_rom_stencils(lattice, origin0, origin1, spacing, nx):  # pragma: no cover
    """Each point's first node of its 4 x 4 stencil on a grid of ``nx`` nodes per row from
    (origin0, origin1) at ``spacing``, and its Catmull-Rom weights along x and y ((N, 4)
    each: the nodes at -1, 0, 1, 2 for the offset t in [0, 1) from node 0).
    """
    n = lattice.shape[0]
    first_node = np.empty(n, np.int64)
    weights = (np.empty((n, 4)), np.empty((n, 4)))
    for m in range(n):
        first = 0
        for axis in range(2):
            position = (lattice[m, axis] - (origin0 if axis == 0 else origin1)) / spacing
            node = int(position) - 1
            t = position - (node + 1)
            t2, t3 = t * t, t * t * t
            w = weights[axis]
            w[m, 0] = 0.5 * (-t + 2 * t2 - t3)
            w[m, 1] = 0.5 * (2 - 5 * t2 + 3 * t3)
            w[m, 2] = 0.5 * (t + 4 * t2 - 3 * t3)
            w[m, 3] = 0.5 * (-t2 + t3)
            first += node if axis == 0 else node * nx
        first_node[m] = first
    return first_node, weights[0], weights[1]


@njit(cache=True, nogil=True, inline="always")
def closer(weights, m, x, best, best_d2, offset):  # pragma: no cover
    """(best, best_d2) after comparing neuron m, whose weights are ``weights[m] + offset``.

    Its squared distance to x is summed column by column and abandoned once it exceeds
    best_d2; equal distances go to the lower index.
    """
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
def winner(weights, active, gate, field, x, radius, offset):  # pragma: no cover
    """The nearest active neuron (of a map's ``weights``, ``active``, Gate and Field) whose
    squared distance to x is at most radius^2, or -1.

    With a field, a neuron's weights are its stored ones plus the field at its lattice
    position (``offset`` is the scratch vector for that, zero outside the moving columns).
    """
    geometry, columns, counts, head, following, _, _ = gate
    with_field = field.counts[0] > 0
    bound = field.bound
    best = -1
    best_d2 = np.nextafter(radius * radius, np.inf)
    if columns[0] < 0:
        for m in range(weights.shape[0]):
            if active[m]:
                if with_field:
                    field_offset(field, m, offset)
                best, best_d2 = closer(weights, m, x, best, best_d2, offset)
        return best
    nx, ny = counts[0], counts[1]
    # stored and current weights differ by at most 1.25^2 (the Catmull-Rom weights' absolute
    # sum) times the largest field value
    slack = CATMULL_ROM_GAIN * bound[0] if with_field else 0.0
    cells = reach(radius + slack, geometry[2], max(nx, ny))
    c0, c1 = columns[0], columns[1]
    x0, x1 = x[c0], x[c1]
    cx = cell(x0, geometry[0], geometry[2], nx)
    cy = cell(x1, geometry[1], geometry[2], ny)
    for gy in range(max(cy - cells, 0), min(cy + cells, ny - 1) + 1):
        for gx in range(max(cx - cells, 0), min(cx + cells, nx - 1) + 1):
            m = head[gy * nx + gx]
            while m >= 0:
                if with_field:
                    # A lower bound of the distance from the stored weights, each gate column
                    # at most slack off: the field is read only where it could matter.
                    low0 = max(abs(weights[m, c0] - x0) - slack, 0.0)
                    low1 = max(abs(weights[m, c1] - x1) - slack, 0.0)
                    if low0 * low0 + low1 * low1 > best_d2 * (1.0 + 1e-12):
                        m = following[m]
                        continue
                    field_offset(field, m, offset)
                best, best_d2 = closer(weights, m, x, best, best_d2, offset)
                m = following[m]
    return best


@njit(cache=True, nogil=True, inline="always")
def field_offset(field, m, offset):  # pragma: no cover
    """Write the field at neuron m (bicubic Catmull-Rom) into ``offset``'s moving columns."""
    _, counts, values, _, first_node, wx, wy, moving_columns, _, _ = field
    nx = counts[0]
    base = first_node[m]
    for q in range(moving_columns.shape[0]):
        column = values[q]
        total = 0.0
        for b in range(4):
            row = base + b * nx
            total += wy[m, b] * (
                wx[m, 0] * column[row]
                + wx[m, 1] * column[row + 1]
                + wx[m, 2] * column[row + 2]
                + wx[m, 3] * column[row + 3]
            )
        offset[moving_columns[q]] = total


@njit(cache=True, nogil=True)
def field_bake(field, weights, active, offset):  # pragma: no cover
    """Add the field into the active neurons' stored weights and clear it."""
    if field.counts[0] == 0:
        return
    moving_columns = field.moving_columns
    for m in range(weights.shape[0]):
        if active[m]:
            field_offset(field, m, offset)
            for q in range(moving_columns.shape[0]):
                k = moving_columns[q]
                weights[m, k] += offset[k]
    field.values[:] = 0.0
    field.bound[0] = 0.0
    offset[:] = 0.0


@njit(cache=True, nogil=True, inline="always")
def field_samples(geometry, counts, gx, gy, px, py, rho, alpha):  # pragma: no cover
    """Sample eq. (2)'s Gaussian around the winner's lattice position (px, py) along each axis
    of a field (its ``geometry``, ``counts``): ``gx[i] = G_x``, ``gy[j] = alpha G_y`` (0 beyond
    3 rho). Returns the node ranges (i_lo, i_hi, j_lo, j_hi) the event updates.
    """
    nx, ny = counts[0], counts[1]
    inverse = 1.0 / (2.0 * rho * rho)
    spacing = 1.0 / geometry[2]
    ci = int((px - geometry[0]) * geometry[2])
    cj = int((py - geometry[1]) * geometry[2])
    i_lo, i_hi = max(ci - FIELD_REACH, 0), min(ci + FIELD_REACH, nx - 1)
    j_lo, j_hi = max(cj - FIELD_REACH, 0), min(cj + FIELD_REACH, ny - 1)
    cutoff = (FIELD_REACH / FIELD_NODES_PER_RHO * rho) ** 2
    for i in range(i_lo, i_hi + 1):
        dist2 = (geometry[0] + i * spacing - px) ** 2
        gx[i] = gaussian(dist2, inverse) if dist2 <= cutoff else 0.0
    for j in range(j_lo, j_hi + 1):
        dist2 = (geometry[1] + j * spacing - py) ** 2
        gy[j] = alpha * gaussian(dist2, inverse) if dist2 <= cutoff else 0.0
    return i_lo, i_hi, j_lo, j_hi


@njit(cache=True, nogil=True, inline="always")
def learn_on_field(
    weights, lattice, gate, field, winner, x, alpha, rho, scratch
):  # pragma: no cover
    """The displacement update of a broad neighbourhood: the winner exactly, its neighbours
    through the field (see the module docstring).
    """
    step, _, offset = scratch
    geometry, counts, values, bound, first_node, wx, wy, moving_columns, gx, gy = field
    nx = counts[0]
    field_offset(field, winner, offset)
    for k in range(weights.shape[1]):
        step[k] = x[k] - (weights[winner, k] + offset[k])
    i_lo, i_hi, j_lo, j_hi = field_samples(
        geometry, counts, gx, gy, lattice[winner, 0], lattice[winner, 1], rho, alpha
    )
    # Each row's nodes as slices, indexed from 0: the compiler then drops the negative-index
    # checks and vectorises the row (2-4x faster than indexing values[row + i]).
    samples = gx[i_lo : i_hi + 1]
    width = i_hi + 1 - i_lo
    largest = 0.0
    if moving_columns.shape[0] == 2:  # the pipeline's case (x, y): both columns in one pass
        first, second = values[0], values[1]
        change0, change1 = step[moving_columns[0]], step[moving_columns[1]]
        largest = max(abs(change0), abs(change1))
        for j in range(j_lo, j_hi + 1):
            row = j * nx + i_lo
            first_row, second_row = first[row : row + width], second[row : row + width]
            g0, g1 = gy[j] * change0, gy[j] * change1
            for i in range(width):
                first_row[i] += g0 * samples[i]
                second_row[i] += g1 * samples[i]
    else:
        for q in range(moving_columns.shape[0]):
            column = values[q]
            change = step[moving_columns[q]]
            largest = max(largest, abs(change))
            for j in range(j_lo, j_hi + 1):
                row = j * nx + i_lo
                column_row = column[row : row + width]
                g = gy[j] * change
                for i in range(width):
                    column_row[i] += g * samples[i]
    bound[0] += alpha * largest
    # What the field now gives the winner, alpha * G_interpolated(0) * step, is taken out of
    # its stored weights so that it moves by exactly alpha * step.
    i0, j0 = first_node[winner] % nx, first_node[winner] // nx
    own_x = (
        wx[winner, 0] * gx[i0]
        + wx[winner, 1] * gx[i0 + 1]
        + wx[winner, 2] * gx[i0 + 2]
        + wx[winner, 3] * gx[i0 + 3]
    )
    own_y = (
        wy[winner, 0] * gy[j0]
        + wy[winner, 1] * gy[j0 + 1]
        + wy[winner, 2] * gy[j0 + 2]
        + wy[winner, 3] * gy[j0 + 3]
    )
    for k in range(weights.shape[1]):
        weights[winner, k] += alpha * step[k]
    for q in range(moving_columns.shape[0]):
        k = moving_columns[q]
        weights[winner, k] -= own_x * own_y * step[k]
    gate_rebin(gate, weights, winner)


@njit(cache=True, nogil=True, inline="always")
def move(weights, m, winner, gain, x, step, displacement, moving_columns):  # pragma: no cover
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
def gate_moves_with(gate, moving_columns):  # pragma: no cover
    """Whether the neighbourhood update moves a gate column (then neighbours are re-binned)."""
    columns = gate.columns
    moves = False
    for q in range(moving_columns.shape[0]):
        k = moving_columns[q]
        moves = moves or (columns[0] >= 0 and (k == columns[0] or k == columns[1]))
    return moves


@njit(cache=True, nogil=True, inline="always")
def learn(
    weights, lattice, active, grid, gate, field, winner, x, alpha, rho, rule, scratch
):  # pragma: no cover
    """Update the winner and its Gaussian neighbourhood towards input x (eq. 1-2).

    ``G = exp(-dist^2 / (2 rho^2))``, 0 beyond 4 rho, dist between lattice positions (or
    weights with ``rule.on_weights``); neighbours only in ``rule.moving_columns``. With a
    field (broad neighbourhoods, see the module docstring) the neighbours move through it.
    """
    step, winner_weight, _ = scratch
    grid_geometry, grid_counts, start, members = grid
    displacement, moving_columns, on_weights = (
        rule.displacement,
        rule.moving_columns,
        rule.on_weights,
    )
    gate_moves = gate_moves_with(gate, moving_columns)
    if field.counts[0] > 0:
        learn_on_field(weights, lattice, gate, field, winner, x, alpha, rho, scratch)
        return
    d = weights.shape[1]
    for k in range(d):
        winner_weight[k] = weights[winner, k]
        step[k] = x[k] - winner_weight[k]
    inverse = 1.0 / (2.0 * rho * rho)
    cutoff = 16.0 * rho * rho
    if on_weights:
        for m in range(weights.shape[0]):
            if not active[m]:
                continue
            dist2 = 0.0
            for k in range(d):
                diff = weights[m, k] - winner_weight[k]
                dist2 += diff * diff
            if dist2 <= cutoff:
                move(
                    weights,
                    m,
                    winner,
                    alpha * gaussian(dist2, inverse),
                    x,
                    step,
                    displacement,
                    moving_columns,
                )
                if gate_moves or m == winner:
                    gate_rebin(gate, weights, m)
        return
    nx, ny = grid_counts[0], grid_counts[1]
    cells = reach(4.0 * rho, grid_geometry[2], max(nx, ny))
    cx = cell(lattice[winner, 0], grid_geometry[0], grid_geometry[2], nx)
    cy = cell(lattice[winner, 1], grid_geometry[1], grid_geometry[2], ny)
    wx, wy = lattice[winner, 0], lattice[winner, 1]
    for gy in range(max(cy - cells, 0), min(cy + cells, ny - 1) + 1):
        for gx in range(max(cx - cells, 0), min(cx + cells, nx - 1) + 1):
            c = gy * nx + gx
            for q in range(start[c], start[c + 1]):
                m = members[q]
                if not active[m]:
                    continue
                dist2 = (lattice[m, 0] - wx) ** 2 + (lattice[m, 1] - wy) ** 2
                if dist2 <= cutoff:
                    move(
                        weights,
                        m,
                        winner,
                        alpha * gaussian(dist2, inverse),
                        x,
                        step,
                        displacement,
                        moving_columns,
                    )
                    if gate_moves or m == winner:
                        gate_rebin(gate, weights, m)


@njit(cache=True, nogil=True)
def half_epoch(
    order, inputs, twin_inputs, trained, twin, state, t, epoch, schedules, rule, scratch
):  # pragma: no cover
    """Present ``inputs[order]`` to one map, with the coupled learning in its twin map.

    ``trained`` (a MapState) is the map being trained (neurons = the other image's features);
    ``twin`` the map whose neurons are the presented features (its input for neuron i is
    ``twin_inputs[winner]``; its gate is empty). Writes ``state[i]`` (winner or -1). Returns
    the updated t (presentations so far). On return both maps' weights are current (their
    fields baked). ``scratch``: a :class:`Scratch` of length d (its offset zero).
    """
    d = inputs.shape[1]
    offset = scratch.offset
    weights, lattice, active, grid, gate, field = trained
    twin_weights, twin_lattice, twin_active, twin_grid, twin_gate, twin_field = twin
    bound = field.bound
    with_twin_field = twin_field.counts[0] > 0
    gate_size = 1.0 / gate.geometry[2] if gate.columns[0] >= 0 else np.inf
    for q in range(order.shape[0]):
        i = order[q]
        t += 1
        clock = t if rule.per_presentation else epoch
        alpha = schedule(schedules.alpha0, schedules.alpha1, clock, rule.inverse)
        rho = schedule(schedules.rho0, schedules.rho1, clock, rule.inverse)
        delta = schedule(schedules.delta0, schedules.delta1, clock, rule.inverse)
        best = winner(weights, active, gate, field, inputs[i], delta, offset)
        state[i] = best
        if best < 0:
            continue
        learn(
            weights, lattice, active, grid, gate, field, best, inputs[i], alpha, rho, rule, scratch
        )
        if CATMULL_ROM_GAIN * bound[0] > gate_size:
            bound[0] = np.abs(field.values).max()
            if CATMULL_ROM_GAIN * bound[0] > gate_size:
                field_bake(field, weights, active, offset)
                gate_fill(gate, weights, active)
        # Coupling: in the twin map, neuron i learns from input vector `best` if its weight
        # lies inside the delta-sphere centred at that input.
        if with_twin_field:
            field_offset(twin_field, i, offset)
        s = 0.0
        for k in range(d):
            diff = twin_weights[i, k] + offset[k] - twin_inputs[best, k]
            s += diff * diff
        if s <= delta * delta:
            learn(
                twin_weights,
                twin_lattice,
                twin_active,
                twin_grid,
                twin_gate,
                twin_field,
                i,
                twin_inputs[best],
                alpha,
                rho,
                rule,
                scratch,
            )
    field_bake(field, weights, active, offset)
    field_bake(twin_field, twin_weights, twin_active, offset)
    return t
