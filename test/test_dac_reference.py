"""The numba kernels of dac.match against the plain-NumPy reference (dac_ros.dac_reference):
same states, matches and final weights, for several seeds and every reading of the paper
(with the exact neighbourhoods: ``neighbourhood_field=False``; test_dac.py bounds the field's
deviation).
test_kernel_checks.py runs these again without the JIT and bounds-checked.
"""

import numpy as np
import pytest

from dac_ros import dac
from dac_ros.attributes import compute_attributes, normalise_pair
from dac_ros.config import pipeline_config
from dac_ros.dac_reference import reference_match
from dac_ros.testing import astronaut_sequence, shifted_feature_sets

READINGS = {
    "pipeline": dict(spatial_columns=(0, 1)),
    "paper": dict(alpha=(0.3, 0.03), rho=(150.0, 3.0), delta=None, update="kohonen"),
    "weights-neighbourhood": dict(
        neighbourhood="weights", update="kohonen", rho=(0.5, 0.2), delta=(1.5, 0.6)
    ),
    "per-presentation": dict(time_unit="presentation", delta=(1.5, 0.5), rho=(60.0, 5.0)),
    "constant": dict(schedule="constant", delta=(0.8, 0.8), max_epochs=4),
    "no-stall-rule": dict(stop_when_stalled=False, max_epochs=5, spatial_columns=(0, 1)),
}


def random_sets(n, seed, d=5):
    """Two sets of n features: 80 % shared (moved 3 px, attributes perturbed), 20 % unshared."""
    rng = np.random.default_rng(seed)
    pos1 = rng.uniform(0, 200, (n, 2))
    shared = rng.random(n) < 0.8
    pos2 = np.where(
        shared[:, None],
        pos1 + [3.0, -2.0] + rng.normal(0, 0.5, (n, 2)),
        rng.uniform(0, 200, (n, 2)),
    )
    rest1 = rng.normal(size=(n, d - 2))
    rest2 = np.where(
        shared[:, None], rest1 + rng.normal(0, 0.1, rest1.shape), rng.normal(size=rest1.shape)
    )
    return pos1, np.hstack([pos1 / 50, rest1]), pos2, np.hstack([pos2 / 50, rest2])


def real_sets(n=40):
    """The n strongest SUSAN corners of two consecutive real frames, pipeline attributes."""
    config = pipeline_config()
    seq = astronaut_sequence(2, seed=1)
    feats = [config.susan.detect(f) for f in seq.frames]
    attrs = [compute_attributes(frame, f, config.attributes) for frame, f in zip(seq.frames, feats)]
    z1, z2, _ = normalise_pair(*attrs, config.attributes)
    return feats[0].xy[:n], z1[:n], feats[1].xy[:n], z2[:n]


def assert_same_run(kernel, reference):
    np.testing.assert_array_equal(kernel.state1, reference.state1)
    np.testing.assert_array_equal(kernel.state2, reference.state2)
    np.testing.assert_array_equal(kernel.matches, reference.matches)
    np.testing.assert_array_equal(kernel.occluded1, reference.occluded1)
    np.testing.assert_array_equal(kernel.occluded2, reference.occluded2)
    np.testing.assert_allclose(kernel.weights1, reference.weights1, rtol=0, atol=1e-9)
    np.testing.assert_allclose(kernel.weights2, reference.weights2, rtol=0, atol=1e-9)
    assert (kernel.epochs, kernel.stop_reason) == (reference.epochs, reference.stop_reason)


@pytest.mark.parametrize("reading", sorted(READINGS))
@pytest.mark.parametrize("seed", [0, 1, 2], ids=lambda s: f"seed{s}")
def test_kernels_equal_the_reference_on_random_sets(reading, seed):
    pos1, attr1, pos2, attr2 = random_sets(30 + 5 * seed, seed)
    config = dac.DacConfig(seed=seed, neighbourhood_field=False, **READINGS[reading])
    kernel = dac.match(pos1, attr1, pos2, attr2, config=config)
    reference = reference_match(pos1, attr1, pos2, attr2, config)
    assert len(reference.matches) >= 5, "a run without matches would check little"
    assert_same_run(kernel, reference)


@pytest.mark.jit_only
@pytest.mark.parametrize("seed", [0, 3])
def test_kernels_equal_the_reference_on_real_features(seed):
    pos1, z1, pos2, z2 = real_sets()
    config = pipeline_config().dac
    config = dac.DacConfig(**{**config.__dict__, "seed": seed, "neighbourhood_field": False})
    kernel = dac.match(pos1, z1, pos2, z2, config=config)
    reference = reference_match(pos1, z1, pos2, z2, config)
    assert len(reference.matches) >= 10 and reference.occluded1.any()
    assert_same_run(kernel, reference)


def test_kernels_equal_the_reference_on_issue_21s_shifted_sets():
    """The small, shifted sets whose gates once ran out of storage: the gate, now with
    widened and clamped cells, still finds the reference's winners.
    """
    rng = np.random.default_rng(2121)
    config = dac.DacConfig(spatial_columns=(0, 1), neighbourhood_field=False)
    matched = 0
    for trial in range(30):
        n1, n2 = (int(n) for n in rng.integers(2, 41, 2))
        pos1, attr1, pos2, attr2, _ = shifted_feature_sets(
            rng, n1, n2, attribute_noise=0.02 if trial % 4 else None
        )
        kernel = dac.match(pos1, attr1, pos2, attr2, config=config)
        assert_same_run(kernel, reference_match(pos1, attr1, pos2, attr2, config))
        matched += len(kernel.matches)
    assert matched >= 30, matched


def test_the_warm_start_equals_the_reference_on_a_rotated_real_pair():
    """With a motion prior the pipeline gives DAC image 2 described from image 1's geometry
    and schedules started at the prior's uncertainty (dac_ros.prior); DAC's own steps are the
    paper's, so the kernels still equal the reference step for step.
    """
    from dac_ros.attributes import attributes_seen_from
    from dac_ros.pipeline import coarse_motion, downscaled
    from dac_ros.prior import warm_dac_config
    from dac_ros.testing import moved_pair

    frame1, frame2, _ = moved_pair(30, 6, seed=4)
    config = pipeline_config()
    prior = coarse_motion(downscaled(frame1, 2), downscaled(frame2, 2), 2, config)
    feats = [config.susan.detect(f) for f in (frame1, frame2)]
    raw1, raw2 = (
        compute_attributes(frame, f, config.attributes) for frame, f in zip((frame1, frame2), feats)
    )
    seen2 = attributes_seen_from(frame2, feats[1], raw2, prior.homography, config.attributes)
    z1, z2, _ = normalise_pair(raw1, seen2, config.attributes)
    warm = warm_dac_config(config.dac, prior, config.prior, 1.25 / 50)
    assert warm.rho[0] < config.dac.rho[0] and warm.delta[0] < config.dac.delta[0]
    warm = dac.DacConfig(**{**warm.__dict__, "neighbourhood_field": False})
    n = 40
    kernel = dac.match(feats[0].xy[:n], z1[:n], feats[1].xy[:n], z2[:n], config=warm)
    reference = reference_match(feats[0].xy[:n], z1[:n], feats[1].xy[:n], z2[:n], warm)
    assert len(reference.matches) >= 10
    assert_same_run(kernel, reference)
