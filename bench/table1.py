"""Table 1 of the DAC paper, reproduced on its synthetic protocol, beside the baselines.

    .venv/bin/python bench/table1.py [--seeds 5] [--quick]

Prints Markdown tables: correct-match percentage (of all N points) averaged over the seeds,
for DAC under each reading of section 2, for DAC with its epipolar refit
(:func:`dac_ros.epipolar_refit.match_with_refit`: F from the default reading's matches, or E
with the focal length known, then DAC again) and for Nasrabadi & Choo, mutual nearest
neighbour, the optimal assignment and the affine oracle; DAC's epochs (both runs' for the
refit); time per run. Then a noise sweep,
larger N and a motion sweep (motion scaled by k, focal 100 and 1000 px).
"""

from __future__ import annotations

import argparse
import sys
import time
from dataclasses import replace
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parent))

from dac_ros import dac
from dac_ros.epipolar_refit import match_with_refit
from dac_ros.testing import correct_rate, synthetic_pair

from baselines import affine_oracle, mutual_nearest, nasrabadi_choo, optimal_assignment

PAPER = {
    "DAC (paper)": {0.0: [100, 100, 100, 100], 1.0: [100, 100, 98.3, 96.9]},
    "Nasrabadi & Choo (paper)": {0.0: [98.2, 95.2, 92.1, 89.1], 1.0: [96.4, 90.6, 87.5, 77.2]},
}

# The paper's schedules in pixels (focal 100 px): alpha 0.3 -> 0.03, rho 1.5 -> 0.03 and
# delta 3 -> 0.03 normalised units, x 100. DacConfig.paper() holds the rest of the paper's
# settings (inverse schedules over epochs, eq. 1 as printed).
PAPER_SCHEDULE = dac.DacConfig.paper(delta=(300.0, 3.0), max_epochs=10)

READINGS = {
    "DAC first reading (t = presentations, eq. 1)": replace(
        PAPER_SCHEDULE, time_unit="presentation"
    ),
    "DAC t = epochs, eq. 1": PAPER_SCHEDULE,
    "DAC t = epochs, eq. 2 on weights": replace(PAPER_SCHEDULE, neighbourhood="weights"),
    "DAC t = epochs, displacement update": replace(PAPER_SCHEDULE, update="displacement"),
    "DAC displacement, alpha 0.1, 50 epochs (default for Table 1)": replace(
        PAPER_SCHEDULE, alpha=(0.1, 0.1), update="displacement", max_epochs=50
    ),
}
DEFAULT_READING = "DAC displacement, alpha 0.1, 50 epochs (default for Table 1)"
REFIT_F = "DAC + epipolar refit (F from its matches), then DAC"
REFIT_E = "DAC + epipolar refit (E: focal known), then DAC"


def scaled(config: dac.DacConfig, focal: float) -> dac.DacConfig:
    """Schedules given for focal 100 px, rescaled to another focal length."""
    s = focal / 100.0
    return replace(
        config, rho=tuple(v * s for v in config.rho), delta=tuple(v * s for v in config.delta)
    )


def run_dac(config: dac.DacConfig):
    def method(a, b, truth, seed):
        result = dac.match(a, a, b, b, config=config, seed=seed)
        return result.matches, result.epochs

    return method


def refit_threshold(noise: float) -> float:
    """MAGSAC's threshold for points with ``noise`` px of noise, as ``match_with_refit``'s
    ``threshold_px`` asks: its 1.5 px default up to 1 px of noise, twice the noise beyond.
    """
    return 1.5 if noise <= 1.0 else 2.0 * noise


def run_refit(config: dac.DacConfig, focal: float | None, noise: float):
    """The default reading, then :func:`match_with_refit`'s second run under F (or E)."""
    camera = None if focal is None else np.diag([focal, focal, 1.0])
    threshold = refit_threshold(noise)

    def method(a, b, truth, seed):
        refit = match_with_refit(
            a, a, b, b, config=config, camera_matrix=camera, threshold_px=threshold, seed=seed
        )
        second = refit.result.epochs if refit.result is not refit.first else 0
        return refit.result.matches, refit.first.epochs + second

    return method


def refits(noise: float, focal: float = 100.0) -> dict:
    config = scaled(READINGS[DEFAULT_READING], focal)
    return {REFIT_F: run_refit(config, None, noise), REFIT_E: run_refit(config, focal, noise)}


METHODS_BASE = {
    "Nasrabadi & Choo (ours)": lambda a, b, t, s: (nasrabadi_choo(a, b, seed=s)[0], None),
    "mutual nearest neighbour": lambda a, b, t, s: (mutual_nearest(a, b), None),
    "optimal assignment": lambda a, b, t, s: (optimal_assignment(a, b), None),
    "affine oracle + assignment": lambda a, b, t, s: (affine_oracle(a, b, t), None),
}


def evaluate(method, n, noise, seeds, *, focal=100.0, motion=1.0):
    rates, epochs, times = [], [], []
    for seed in range(seeds):
        a, b, truth = synthetic_pair(n, seed, noise=noise, focal=focal, motion=motion)
        start = time.perf_counter()
        matches, ep = method(a, b, truth, seed)
        times.append(time.perf_counter() - start)
        rates.append(correct_rate(matches, truth))
        if ep is not None:
            epochs.append(ep)
    return 100 * np.mean(rates), (np.mean(epochs) if epochs else None), np.median(times)


def table(
    title,
    sizes,
    noise,
    seeds,
    methods,
    *,
    focal=100.0,
    motion=1.0,
    paper=None,
    skip=lambda name, n: False,
):
    print(f"\n### {title}\n")
    print("| method | " + " | ".join(f"N={n}" for n in sizes) + " | epochs | time/run |")
    print("|---|" + "---|" * (len(sizes) + 2))
    for name, values in (paper or {}).items():
        print(f"| {name} | " + " | ".join(f"{v:.1f}" for v in values) + " | 2 | |")
    for name, method in methods.items():
        cells, eps, times = [], [], []
        for n in sizes:
            if skip(name, n):
                cells.append("—")
                continue
            rate, ep, t = evaluate(method, n, noise, seeds, focal=focal, motion=motion)
            cells.append(f"{rate:.1f}")
            if ep is not None:
                eps.append(ep)
            times.append(t)
        ep_text = "/".join(f"{e:.1f}" for e in eps) if eps else ""
        time_text = f"{1000 * max(times):.1f} ms (max)" if times else ""
        print(f"| {name} | " + " | ".join(cells) + f" | {ep_text} | {time_text} |", flush=True)


def main(argv=None):
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--seeds", type=int, default=5)
    parser.add_argument("--quick", action="store_true", help="Table 1 cells only")
    args = parser.parse_args(argv)
    dac.match(np.zeros((2, 2)), np.zeros((2, 2)), np.ones((2, 2)), np.ones((2, 2)))  # JIT warm-up
    sizes = [10, 30, 70, 100]
    readings = {name: run_dac(cfg) for name, cfg in READINGS.items()}
    print("Correct matches in % of N (mean of", args.seeds, "seeds); focal 100 px, sigma in px.")
    for noise, label in ((0.0, "noiseless"), (1.0, "noisy, sigma = 1 px")):
        table(
            f"Table 1, {label}",
            sizes,
            noise,
            args.seeds,
            readings | refits(noise) | METHODS_BASE,
            paper={k: v[noise] for k, v in PAPER.items()},
        )
    if args.quick:
        return
    default = {DEFAULT_READING: run_dac(READINGS[DEFAULT_READING])}
    best = default | refits(1.0) | METHODS_BASE
    for noise in (0.0, 0.5, 1.0, 2.0, 4.0):
        methods = default | refits(noise) | METHODS_BASE
        table(f"Noise sweep, sigma = {noise} px", sizes, noise, args.seeds, methods)
    table(
        "Larger N, sigma = 1 px",
        [300, 1000],
        1.0,
        args.seeds,
        best,
        skip=lambda name, n: name.startswith("Nasrabadi") and n > 300,
    )
    for focal in (100.0, 1000.0):
        for motion in (1.0, 0.5, 0.25, 0.1):
            cfg = {DEFAULT_READING: run_dac(scaled(READINGS[DEFAULT_READING], focal))}
            cfg |= refits(1.0, focal)
            table(
                f"Motion sweep: k = {motion}, focal {focal:.0f} px, sigma = 1 px",
                sizes,
                1.0,
                args.seeds,
                cfg | METHODS_BASE,
                focal=focal,
                motion=motion,
            )


if __name__ == "__main__":
    main()
