"""DAC: tiny hand-built cases, occlusion, uniqueness, the synthetic protocol, determinism,
errors.
"""

import numpy as np
import pytest

from dac_ros import dac
from dac_ros.kernels import som, som_driver, som_state
from dac_ros.testing import (
    assert_dac_result_valid,
    correct_rate,
    shifted_feature_sets,
    synthetic_pair,
)

SMALL = dict(alpha=(0.3, 0.03), rho=(20.0, 1.0), delta=(5.0, 5.0))


def test_two_points_each_side_match_in_one_epoch():
    pos1 = np.array([[10.0, 10.0], [50.0, 10.0]])
    pos2 = pos1 + [1.0, 0.5]
    attr1 = np.array([[0.0, 0.0], [10.0, 0.0]])
    attr2 = np.array([[10.2, 0.1], [0.1, -0.2]])  # image 2 lists them the other way round
    result = dac.match(pos1, attr1, pos2, attr2, **SMALL)
    assert result.matches.tolist() == [[0, 1], [1, 0]]
    assert result.converged and result.epochs == 1
    assert not result.occluded1.any() and not result.occluded2.any()
    np.testing.assert_allclose(result.distances, [np.hypot(0.1, 0.2), np.hypot(0.2, 0.1)])


def test_a_feature_without_counterpart_is_occluded_in_its_own_map():
    pos1 = np.array([[10.0, 10.0], [50.0, 10.0], [30.0, 40.0]])
    attr1 = np.array([[0.0, 0.0], [10.0, 0.0], [100.0, 100.0]])  # the third has no twin
    pos2 = np.array([[11.0, 10.0], [51.0, 10.0]])
    attr2 = np.array([[0.3, 0.0], [10.0, 0.4]])
    result = dac.match(pos1, attr1, pos2, attr2, **SMALL)
    assert result.occluded1.tolist() == [False, False, True]
    assert result.occluded2.tolist() == [False, False]
    assert result.state1.tolist() == [0, 1, -1]
    assert result.matches.tolist() == [[0, 0], [1, 1]]
    assert result.converged


def test_occlusion_in_image_2_shows_in_occlusion_map_2():
    result = dac.match(
        np.array([[0.0, 0.0]]),
        np.array([[1.0]]),
        np.array([[0.0, 0.0], [5.0, 5.0]]),
        np.array([[1.1], [50.0]]),
        **SMALL,
    )
    assert result.occluded2.tolist() == [False, True]
    assert result.matches.tolist() == [[0, 0]]


@pytest.mark.parametrize("seed", range(5))
def test_matches_are_unique_in_both_images(seed):
    rng = np.random.default_rng(seed)
    pos1, pos2 = rng.uniform(0, 100, (40, 2)), rng.uniform(0, 100, (35, 2))
    attr1, attr2 = rng.normal(size=(40, 4)), rng.normal(size=(35, 4))
    result = dac.match(pos1, attr1, pos2, attr2, seed=seed, max_epochs=5)
    assert len(np.unique(result.matches[:, 0])) == len(result.matches)
    assert len(np.unique(result.matches[:, 1])) == len(result.matches)
    # a match is never occluded, and every match is confirmed by both state variables
    assert not result.occluded1[result.matches[:, 0]].any()
    assert np.all(result.state1[result.matches[:, 0]] == result.matches[:, 1])
    assert np.all(result.state2[result.matches[:, 1]] == result.matches[:, 0])


def test_synthetic_protocol_small_motion():
    config = dict(alpha=(0.1, 0.1), rho=(150.0, 3.0), delta=(300.0, 3.0), max_epochs=50)
    rates = []
    for seed in range(5):
        a, b, truth = synthetic_pair(30, seed, noise=1.0, motion=0.25)
        rates.append(correct_rate(dac.match(a, a, b, b, seed=seed, **config).matches, truth))
    # Measured 0.947 with these seeds; the optimal assignment on the same points gets 0.933.
    assert np.mean(rates) >= 0.93


def test_first_reading_collapses_as_the_issue_reports():
    a, b, truth = synthetic_pair(30, 0, noise=1.0)
    result = dac.match(
        a,
        a,
        b,
        b,
        alpha=(0.3, 0.03),
        rho=(150, 3),
        delta=(300, 3),
        time_unit="presentation",
        update="kohonen",
    )
    assert correct_rate(result.matches, truth) == 0.0
    assert result.occluded1.mean() > 0.9


def test_same_seed_same_result_and_seed_matters():
    a, b, _ = synthetic_pair(50, 3, noise=1.0)
    paper = dac.DacConfig.paper(max_epochs=5)  # pixel coordinates: the heuristic delta
    first = dac.match(a, a, b, b, config=paper, seed=7)
    again = dac.match(a, a, b, b, config=paper, seed=7)
    other = dac.match(a, a, b, b, config=paper, seed=8)
    np.testing.assert_array_equal(first.matches, again.matches)
    np.testing.assert_array_equal(first.state1, again.state1)
    assert not (
        np.array_equal(first.state1, other.state1) and np.array_equal(first.state2, other.state2)
    )


def test_empty_and_one_point_inputs():
    empty = dac.match(np.zeros((0, 2)), np.zeros((0, 3)), np.zeros((4, 2)), np.zeros((4, 3)))
    assert empty.matches.shape == (0, 2) and empty.occluded2.tolist() == [True] * 4
    assert empty.occluded1.shape == (0,)
    one = dac.match(
        np.array([[1.0, 2.0]]),
        np.array([[0.5]]),
        np.array([[1.5, 2.0]]),
        np.array([[0.6]]),
        **SMALL,
    )
    assert one.matches.tolist() == [[0, 0]] and one.converged


@pytest.mark.parametrize("bad_value", [np.nan, np.inf, -np.inf])
def test_non_finite_attributes_are_rejected(bad_value):
    attr = np.ones((3, 2))
    attr[1, 1] = bad_value
    with pytest.raises(ValueError, match=r"attr2 contains NaN or inf \(first at row 1, column 1\)"):
        dac.match(np.zeros((3, 2)), np.ones((3, 2)), np.zeros((3, 2)), attr)


@pytest.mark.parametrize(
    "kwargs,match",
    [
        (dict(schedule="linear"), "schedule"),
        (dict(time_unit="second"), "time_unit"),
        (dict(alpha=(0.3, -1)), "alpha"),
        (dict(alpha=(1.5, 0.1)), r"alpha values must lie in \(0, 1\]"),
        (dict(max_epochs=0), "max_epochs"),
        (dict(delta=(1.0,)), "delta"),
    ],
)
def test_invalid_parameters_are_rejected(kwargs, match):
    with pytest.raises(ValueError, match=match):
        dac.match(np.zeros((2, 2)), np.zeros((2, 1)), np.zeros((2, 2)), np.zeros((2, 1)), **kwargs)


def test_shape_mismatches_are_rejected():
    with pytest.raises(ValueError, match=r"attr2 must have shape \(N, 3\)"):
        dac.match(np.zeros((2, 2)), np.zeros((2, 3)), np.zeros((2, 2)), np.zeros((2, 4)))
    with pytest.raises(ValueError, match="row counts differ"):
        dac.match(np.zeros((2, 2)), np.zeros((3, 3)), np.zeros((2, 2)), np.zeros((2, 3)))


def test_delta_heuristic_matches_brute_force_and_sampling_is_close():
    from scipy.spatial.distance import pdist

    rng = np.random.default_rng(1)
    a, b = rng.normal(size=(60, 5)), rng.normal(size=(40, 5))
    distances = pdist(np.vstack([a, b]))
    expected = 1.15 * (distances.mean() - distances.std())
    assert dac.delta_heuristic(a, b) == pytest.approx(expected, rel=1e-9)
    assert dac.delta_heuristic(a, b, max_pairs=2000) == pytest.approx(expected, rel=0.05)
    result = dac.match(np.zeros((60, 2)), a, np.zeros((40, 2)), b, delta=None, max_epochs=1)
    assert result.delta == pytest.approx(expected, rel=1e-9)


def test_inverse_schedule_floors_at_the_final_value():
    assert [dac.schedule_value(0.3, 0.03, t) for t in (1, 2, 10, 20)] == pytest.approx(
        [0.3, 0.15, 0.03, 0.03]
    )
    assert dac.schedule_value(0.3, 0.03, 5, "constant") == 0.3


def test_spatial_columns_must_exist():
    with pytest.raises(ValueError, match="spatial_columns"):
        dac.match(
            np.zeros((2, 2)),
            np.zeros((2, 3)),
            np.zeros((2, 2)),
            np.zeros((2, 3)),
            spatial_columns=(5,),
        )
    with pytest.raises(ValueError, match="spatial_columns must be column indices"):
        dac.DacConfig(spatial_columns=(-1,))


def learn(weights, lattice, x, alpha, rho, displacement, moving_columns):
    """som.learn for winner 0 on every neuron (lattice neighbourhood, no gate)."""
    d, active = weights.shape[1], np.ones(len(weights), bool)
    moving_columns = np.array(moving_columns)
    no_field = som_state.displacement_field(lattice, active, rho, moving_columns, enabled=False)
    som.learn(
        weights,
        lattice,
        active,
        som_state.lattice_grid(lattice),
        som_state.empty_gate(len(weights)),
        no_field,
        0,
        x,
        alpha,
        rho,
        _rule(moving_columns, displacement),
        _scratch(d),
    )


def _scratch(d):
    return som.Scratch(np.empty(d), np.empty(d), np.zeros(d))


def _rule(moving_columns, displacement=True):
    """The learning rule of a lattice neighbourhood, t counting epochs, inverse schedules."""
    return som_state.LearningRule(
        np.asarray(moving_columns, np.int64), True, False, False, displacement
    )


def test_neighbours_follow_the_winner_only_in_the_moving_columns():
    # Winner 0 at lattice (0, 0), neighbour 1 at (3, 4): G = exp(-25 / (2 * 5^2)).
    weights = np.array([[0.0, 0.0, 1.0], [10.0, 10.0, 7.0]])
    lattice = np.array([[0.0, 0.0], [3.0, 4.0]])
    x = np.array([2.0, -1.0, 4.0])
    learn(weights, lattice, x, 0.5, 5.0, True, [0, 1])
    gain = 0.5 * np.exp(-0.5)
    np.testing.assert_allclose(weights[0], [1.0, -0.5, 2.5])  # winner: all columns, alpha (x - w)
    np.testing.assert_allclose(weights[1], [10 + gain * 2, 10 - gain * 1, 7.0])  # x/y only
    kohonen = np.array([[0.0, 0.0, 1.0], [10.0, 10.0, 7.0]])
    learn(kohonen, lattice, x, 0.5, 5.0, False, [0, 1, 2])
    np.testing.assert_allclose(
        kohonen[1], [10 + gain * (2 - 10), 10 + gain * (-1 - 10), 7 + gain * (4 - 7)]
    )
    beyond = np.array([[0.0, 0.0, 1.0], [10.0, 10.0, 7.0]])
    learn(beyond, np.array([[0.0, 0.0], [12.0, 16.1]]), x, 0.5, 5.0, True, [0, 1, 2])
    np.testing.assert_array_equal(beyond[1], [10.0, 10.0, 7.0])  # beyond 4 rho = 20 px: cut off


@pytest.mark.jit_only
def test_presentations_in_blocks_equal_one_kernel_call_per_half_epoch(monkeypatch):
    rng = np.random.default_rng(7)
    pos1 = rng.uniform(0, 640, (1300, 2))
    pos2 = pos1 + rng.normal(0, 1, pos1.shape)
    attr1 = np.hstack([pos1 / 50, rng.normal(size=(1300, 3))])
    attr2 = np.hstack([pos2 / 50, attr1[:, 2:] + rng.normal(0, 0.05, (1300, 3))])
    blocked = dac.match(pos1, attr1, pos2, attr2, max_epochs=3, delta=(1.0, 0.5))
    monkeypatch.setattr(som_driver, "NEURON_VISITS_PER_CALL", 10**12)
    whole = dac.match(pos1, attr1, pos2, attr2, max_epochs=3, delta=(1.0, 0.5))
    assert len(blocked.matches) > 1000
    for name in ("matches", "state1", "state2", "occluded1", "occluded2", "distances"):
        np.testing.assert_array_equal(getattr(blocked, name), getattr(whole, name), err_msg=name)
    assert (blocked.epochs, blocked.stop_reason) == (whole.epochs, whole.stop_reason)


def test_a_passed_deadline_stops_dac_with_a_result_marked_not_converged():
    import time

    rng = np.random.default_rng(3)
    pos = rng.uniform(0, 100, (30, 2))
    result = dac.match(
        pos, pos / 10, pos + 0.5, (pos + 0.5) / 10, **SMALL, deadline=time.perf_counter() - 1.0
    )
    assert (result.stop_reason, result.converged, result.epochs) == ("deadline", False, 1)
    # nothing was presented: no match, and no occlusion inferred from an unfinished half epoch
    assert len(result.matches) == 0 and not result.occluded1.any() and not result.occluded2.any()
    far = dac.match(
        pos, pos / 10, pos + 0.5, (pos + 0.5) / 10, **SMALL, deadline=time.perf_counter() + 3600
    )
    assert far.converged and len(far.matches) == 30


def field_event(weights, lattice, active, grid, gate, field, winner, x, alpha, rho):
    """som.learn of one winner with the displacement rule in the x, y columns."""
    som.learn(
        weights,
        lattice,
        active,
        grid,
        gate,
        field,
        winner,
        x,
        alpha,
        rho,
        _rule(np.array([0, 1])),
        _scratch(weights.shape[1]),
    )


def test_a_field_event_moves_every_neighbour_within_one_percent_of_eq_1():
    """One broad-neighbourhood update through the field, against eq. (1) computed exactly:
    every neighbour within 1.2 % of alpha |step|, the winner exact, other columns untouched.
    """
    rng = np.random.default_rng(5)
    n, d, rho, alpha = 3000, 4, 90.0, 0.1
    lattice = rng.uniform(0, [640, 480], (n, 2))
    weights = np.hstack([lattice / 50, rng.normal(size=(n, 2))])
    active, moving_columns = np.ones(n, bool), np.array([0, 1])
    field = som_state.displacement_field(lattice, active, rho, moving_columns, enabled=True)
    assert field.counts[0] > 0, "the field must be chosen for this broad a neighbourhood"
    grid, no_gate = som_state.lattice_grid(lattice), som_state.empty_gate(n)
    for winner in (0, 17, int(np.argmin(lattice[:, 0]))):  # one at the image border
        before = weights.copy()
        x = before[winner] + [0.3, -0.2, 0.5, 0.1]
        field_event(weights, lattice, active, grid, no_gate, field, winner, x, alpha, rho)
        som.field_bake(field, weights, active, np.zeros(d))
        step = x - before[winner]
        dist2 = ((lattice - lattice[winner]) ** 2).sum(axis=1)
        gain = alpha * np.where(dist2 <= 16 * rho * rho, np.exp(-dist2 / (2 * rho * rho)), 0.0)
        exact = before[:, :2] + gain[:, None] * step[:2]
        error = np.abs(weights[:, :2] - exact).max(axis=1) / (alpha * np.abs(step[:2]).max())
        assert error.max() <= 0.012
        assert error.max() > 1e-6  # interpolated, not exact: the field path ran
        np.testing.assert_allclose(weights[winner], before[winner] + alpha * step, atol=1e-12)
        others = np.arange(n) != winner
        np.testing.assert_array_equal(weights[others, 2:], before[others, 2:])


@pytest.mark.jit_only
def test_the_field_changes_few_matches_on_real_frames():
    from dac_ros.attributes import compute_attributes, normalise_pair
    from dac_ros.config import pipeline_config
    from dac_ros.testing import astronaut_sequence

    config = pipeline_config()
    seq = astronaut_sequence(2, seed=0)
    feats = [config.susan.detect(f) for f in seq.frames]
    z1, z2, _ = normalise_pair(
        *(compute_attributes(f, ft, config.attributes) for f, ft in zip(seq.frames, feats)),
        config.attributes,
    )
    fast = dac.match(feats[0].xy, z1, feats[1].xy, z2, config=config.dac)
    exact = dac.match(
        feats[0].xy, z1, feats[1].xy, z2, config=config.dac, neighbourhood_field=False
    )
    assert not np.array_equal(fast.weights1, exact.weights1)  # the field was used
    a, b = set(map(tuple, fast.matches)), set(map(tuple, exact.matches))
    assert len(a & b) >= 0.97 * max(len(a), len(b))
    correct = [
        seq.correct(0, feats[0].xy[m[:, 0]], feats[1].xy[m[:, 1]]).mean()
        for m in (fast.matches, exact.matches)
    ]
    assert correct[0] >= correct[1] - 0.01


@pytest.mark.jit_only
def test_one_position_array_for_both_images_gives_the_same_run():
    """The maps keep separate state even when the caller passes one array twice."""
    rng = np.random.default_rng(11)
    pos = rng.uniform(0, [640, 480], (400, 2))
    attr1 = np.hstack([pos / 50, rng.normal(size=(400, 3))])
    attr2 = attr1 + rng.normal(0, 0.02, attr1.shape)
    shared = dac.match(pos, attr1, pos, attr2)
    separate = dac.match(pos, attr1, pos.copy(), attr2)
    np.testing.assert_array_equal(shared.matches, separate.matches)
    np.testing.assert_array_equal(shared.weights2, separate.weights2)
    assert len(shared.matches) > 300


# --- Issue 21: the gate's cells must fit their storage ------------------------------------


def test_small_shifted_sets_run_in_bounds_and_give_valid_results():
    """Issue 21's trials: 1-40 points per image under a common N(0, 60 px) shift. Before the
    fix a third of them indexed past the gate's ``head`` (IndexError without the JIT, a
    SIGSEGV with it). In the issue's form the non-coordinate columns are independent noise
    (few matches); where they are alike in both images, DAC matches them correctly.
    """
    config = dac.DacConfig(spatial_columns=(0, 1))
    rng = np.random.default_rng(21)
    matched = correct = 0
    for trial in range(400):
        n1, n2 = (int(n) for n in rng.integers(1, 41, 2))
        alike = trial % 2 == 1
        pos1, attr1, pos2, attr2, source = shifted_feature_sets(
            rng, n1, n2, attribute_noise=0.02 if alike else None
        )
        result = dac.match(pos1, attr1, pos2, attr2, config=config)
        assert_dac_result_valid(result, n1, n2)
        if alike:
            matched += len(result.matches)
            correct += int((source[result.matches[:, 1]] == result.matches[:, 0]).sum())
    assert matched > 300 and correct >= 0.95 * matched


@pytest.mark.parametrize(
    "extent",
    [(0.0, 0.0), (1e4, 0.0), (0.0, 1e4), (16.0, 12.0), (1e12, 1e-9), (1e12, 1e12), (np.inf, 1.0)],
)
@pytest.mark.parametrize("limit", [32, 496, 16016])
def test_gate_cells_never_exceed_the_limit(extent, limit):
    size, (nx, ny) = som_state.gate_cells(np.array(extent), 0.125, limit)
    assert nx >= 1 and ny >= 1 and nx * ny <= limit and size >= 0.125


def test_a_gated_winner_search_equals_the_full_scan_on_degenerate_layouts():
    """All neurons on one line, in one cell, or far outside the grid's first extent: the
    gate's clamped cells still find the full scan's winner.
    """
    rng = np.random.default_rng(5)
    layouts = [
        np.c_[rng.uniform(0, 1e3, 60), np.zeros(60)],  # a horizontal line
        np.full((60, 2), 3.0) + rng.normal(0, 1e-3, (60, 2)),  # one cell
        rng.uniform(0, 16, (60, 2)),
    ]
    for positions in layouts:
        weights = np.hstack([positions, rng.normal(0, 0.3, (60, 3))])
        active = rng.random(60) > 0.2
        for delta in (0.05, 0.5, 5.0):
            gate = som_state.filled_gate(weights, active, (0, 1), delta)
            nx, ny = gate.counts
            assert nx * ny <= len(gate.head) <= 16 * 60 + 16
            no_field = som_state.no_field(np.arange(2))
            for x in np.vstack([weights[:5] + 0.01, rng.normal(0, 50, (20, 5))]):
                gated = som.winner(weights, active, gate, no_field, x, delta, np.zeros(5))
                full = som.winner(
                    weights, active, som_state.empty_gate(60), no_field, x, delta, np.zeros(5)
                )
                assert gated == full


def test_a_gated_winner_search_with_a_field_equals_the_full_scan():
    """With a field pending (neighbours moved but not baked), the gate searches the cells
    within delta plus the field's slack and skips a neuron whose stored weights are more than
    the slack too far in the gate columns; the full scan reads the field at every neuron.
    Both find the same winner, at several deltas and with the field's bound both small and
    near a gate cell.
    """
    rng = np.random.default_rng(8)
    n, d, rho, alpha = 600, 5, 40.0, 0.3
    lattice = rng.uniform(0, [640, 480], (n, 2))
    weights = np.hstack([lattice / 40, rng.normal(0, 0.2, (n, d - 2))])
    active = rng.random(n) > 0.1
    moving_columns = np.array([0, 1])
    grid = som_state.lattice_grid(lattice)
    checked = 0
    for delta in (0.1, 0.3, 1.0):
        trained = weights.copy()
        field = som_state.displacement_field(lattice, active, rho, moving_columns, enabled=True)
        assert field.counts[0] > 0
        gate = som_state.filled_gate(trained, active, (0, 1), delta)
        for event in range(40):
            winner = int(rng.choice(np.flatnonzero(active)))
            x = trained[winner] + rng.normal(0, 1.0, d)
            field_event(trained, lattice, active, grid, gate, field, winner, x, alpha, rho)
            if event % 8:
                continue
            assert field.bound[0] > 0
            current = trained.copy()  # the weights the field gives, probed near them
            for m in range(n):
                offset = np.zeros(d)
                som.field_offset(field, m, offset)
                current[m] += offset
            probes = current[rng.integers(0, n, 20)] + rng.normal(0, delta / 3, (20, d))
            for x in probes:
                gated = som.winner(trained, active, gate, field, x, delta, np.zeros(d))
                full = som.winner(
                    trained, active, som_state.empty_gate(n), field, x, delta, np.zeros(d)
                )
                assert gated == full
                checked += gated >= 0
    assert checked > 100  # most probes have a winner: the comparison is not vacuous


def test_a_borrowed_array_is_the_same_memory():
    """The kernels' borrowed views (no reference count) read and write the array itself, also
    a strided one, with its shape and strides.
    """
    from numba import njit

    @njit
    def write_through(array):
        view = som.borrowed(array)
        view[1, 0] += 10.0
        return view.shape[0], view.shape[1], view.strides[0], view[1].sum()

    base = np.arange(24.0).reshape(4, 6)
    strided = base[::2, 1::2]  # rows 0 and 2, columns 1, 3, 5
    assert write_through(strided) == (2, 3, strided.strides[0], 13 + 10 + 15 + 17)
    assert base[2, 1] == 23.0


LAYOUTS = {
    "random": np.random.default_rng(3).uniform(0, [640, 480], (500, 2)),
    "one point": np.full((1, 2), 7.5),
    "a line": np.c_[np.linspace(0, 900, 40), np.zeros(40)],
    "duplicates": np.repeat(np.random.default_rng(4).uniform(0, 50, (10, 2)), 5, axis=0),
}


@pytest.mark.parametrize("name", LAYOUTS)
def test_the_state_builders_equal_their_numpy_formulation(name):
    """lattice_grid's counting sort, the field's stencils and the boxes are the NumPy
    expressions they replaced, bit for bit (the kernels' results then do not change).
    """
    lattice = LAYOUTS[name]
    grid = som_state.lattice_grid(lattice)
    low, size = lattice.min(axis=0), 1.0 / grid.geometry[2]
    assert grid.geometry[:2].tolist() == low.tolist()
    cells = np.minimum(((lattice - low) / size).astype(np.int64), grid.counts - 1) @ np.array(
        [1, grid.counts[0]]
    )
    np.testing.assert_array_equal(grid.members, np.argsort(cells, kind="stable"))
    np.testing.assert_array_equal(
        grid.start[1:], np.cumsum(np.bincount(cells, minlength=grid.counts.prod()))
    )

    moving = np.array([0, 1])
    field = som_state.displacement_field(lattice, np.ones(len(lattice), bool), 60.0, moving, True)
    assert (field.counts[0] > 0) == (len(lattice) > 16)  # (fewer: exact moves are cheaper)
    if field.counts[0] > 0:
        spacing = 1.0 / field.geometry[2]
        position = (lattice - field.geometry[:2]) / spacing
        first = position.astype(np.int64) - 1
        np.testing.assert_array_equal(field.first_node, first[:, 1] * field.counts[0] + first[:, 0])
        t = position - (first + 1)
        t2, t3 = t * t, t * t * t
        for axis, weights in enumerate((field.weights_x, field.weights_y)):
            a, a2, a3 = t[:, axis], t2[:, axis], t3[:, axis]
            expected = 0.5 * np.stack(
                [-a + 2 * a2 - a3, 2 - 5 * a2 + 3 * a3, a + 4 * a2 - 3 * a3, -a2 + a3], axis=1
            )
            np.testing.assert_array_equal(weights, expected)

    active = np.arange(len(lattice)) % 3 != 1
    box = som.column_box(lattice, 0, 1, active)
    chosen = lattice[active]
    assert box == (*chosen.min(axis=0), *chosen.max(axis=0))
    assert np.isnan(som.column_box(lattice, 0, 1, np.zeros(len(lattice), bool))).all()


@pytest.mark.parametrize("bad", [1e13, -1e300])
def test_values_beyond_the_magnitude_limit_are_rejected(bad):
    pos = np.zeros((3, 2))
    attr = np.ones((3, 2))
    wild = pos.copy()
    wild[2, 1] = bad
    with pytest.raises(ValueError, match=r"pos2 has a value beyond .* row 2, column 1"):
        dac.match(pos, attr, wild, attr)
