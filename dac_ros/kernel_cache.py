"""The numba kernels' on-disk cache: which kernels still need compiling, and compiling them
ahead of the first frame (``dac_warm_up``, run by ``make setup``; a Dockerfile or a colcon
workspace runs it once after installing).

numba compiles a kernel on its first call and, with ``cache=True``, keeps the machine code
in a ``__pycache__`` folder beside the module (or under ``NUMBA_CACHE_DIR``), keyed to a hash
of the module's source: a reinstall of the same source keeps it, a changed kernel module
compiles again. Compiling the pipeline's kernels takes one to two minutes on two cores;
loading them from the cache, about a second.
"""

from __future__ import annotations

import argparse
import importlib
import sys
import time

from numba.core.dispatcher import Dispatcher

__all__ = [
    "WARM_UP_KERNELS",
    "compiling_notice",
    "main",
    "print_notice_if_compiling",
    "uncached_kernels",
]

#: The kernels :func:`dac_ros.pipeline.warm_up` leaves in the cache with the default settings
#: and SUSAN's spacing (``susan.min_distance``, often set on a running node); each its own
#: cache entry, the others are compiled into them. Some settings call more (SUSAN's quick
#: rule, edges, an unset delta): those compile at their first frame.
WARM_UP_KERNELS = (
    "dac_ros.kernels.gaussian._vertical_pass",
    "dac_ros.kernels.gaussian._horizontal_pass",
    "dac_ros.kernels.neighbours._local_median",
    "dac_ros.kernels.affine._affine_fits",
    "dac_ros.kernels.affine._solve3",
    "dac_ros.kernels.patch_halves._half_correlations",
    "dac_ros.kernels.som.schedule",
    "dac_ros.kernels.som.gate_fill",
    "dac_ros.kernels.som.column_box",
    "dac_ros.kernels.som.binned_members",
    "dac_ros.kernels.som.catmull_rom_stencils",
    "dac_ros.kernels.som.field_bake",
    "dac_ros.kernels.som.half_epoch",
    "dac_ros.kernels.som_driver.borrowed_map",
    "dac_ros.kernels.som_driver.borrowed_half_epoch",
    "dac_ros.kernels.susan_kernels.usan_moments",
    "dac_ros.kernels.susan_kernels.corner_responses",
    "dac_ros.kernels.susan_kernels.corner_points",
    "dac_ros.kernels.susan_kernels.local_maxima",
    "dac_ros.kernels.susan_kernels.spaced",
    "dac_ros.kernels.susan_kernels.spaced_after",
    "dac_ros.kernels.susan_kernels.near_any",
    "dac_ros.kernels.susan_kernels.corner_features",
    "dac_ros.kernels.usan_vector._corner_rows_full_table",
    "dac_ros.attributes._bilinear_grid",
    "dac_ros.attributes._bilinear_mapped",
)
#: s to compile :data:`WARM_UP_KERNELS` from nothing (2-core x86-64 VM: 70-100 s, the more
#: the busier); the notice scales it by the share missing.
FULL_COMPILE_S = 80.0


def _kernel(name: str) -> Dispatcher | None:
    """The kernel ``module.name``; None without the JIT (``NUMBA_DISABLE_JIT``: a plain
    function, nothing to compile).
    """
    module_name, _, function = name.rpartition(".")
    kernel = getattr(importlib.import_module(module_name), function)
    return kernel if isinstance(kernel, Dispatcher) else None


def _cached(kernel: Dispatcher) -> bool:
    """Whether the cache holds machine code of ``kernel``'s current source (numba's index of
    it names at least one compiled signature; a stale or missing index names none).
    """
    # numba's FunctionCache (a NullCache, without an index, when caching is off)
    index_file = getattr(kernel._cache, "_cache_file", None)  # type: ignore[attr-defined]
    if index_file is None:
        return True  # caching is off: nothing to compile ahead
    return bool(index_file._load_index())


def uncached_kernels() -> list[str]:
    """The kernels of :data:`WARM_UP_KERNELS` with nothing in the cache (each compiles on
    its first use).
    """
    kernels = {name: _kernel(name) for name in WARM_UP_KERNELS}
    return [name for name, kernel in kernels.items() if kernel is not None and not _cached(kernel)]


def compiling_notice(missing: list[str]) -> str:
    """The line logged before compiling: what happens, for about how long, how to avoid it."""
    share = len(missing) / len(WARM_UP_KERNELS)
    return (
        f"compiling the matcher's kernels (first run after install, about "
        f"{max(round(FULL_COMPILE_S * share), 1)} s; {len(missing)} not in numba's cache; "
        "dac_warm_up compiles them ahead)"
    )


def print_notice_if_compiling(program: str) -> None:
    """Print :func:`compiling_notice` on stderr as ``program``'s line, if any kernel is not in
    the cache (the command-line tools, before their first pair).
    """
    missing = uncached_kernels()
    if missing:
        print(f"{program}: {compiling_notice(missing)}", file=sys.stderr, flush=True)


def main(argv: list[str] | None = None) -> int:
    """``dac_warm_up``: compile (or load) every kernel into numba's cache and say where."""
    parser = argparse.ArgumentParser(
        prog="dac_warm_up",
        description="Compile dac_ros's numba kernels into their cache, so that the first "
        "dac_node, dac_bag or dac_match after an install starts in seconds. Run it once after "
        "installing (make setup does; in a Dockerfile, after pip install or colcon build).",
    )
    parser.add_argument("-q", "--quiet", action="store_true", help="print nothing when done")
    args = parser.parse_args(argv)
    from .pipeline import warm_up  # the whole pipeline: only once the arguments are good

    if _kernel(WARM_UP_KERNELS[0]) is None:
        print("dac_warm_up: the JIT is off (NUMBA_DISABLE_JIT): nothing to compile")
        return 0
    started = time.perf_counter()
    missing = uncached_kernels()
    if missing and not args.quiet:
        print(compiling_notice(missing), flush=True)
    warm_up()
    left = uncached_kernels()
    if left:
        print(f"dac_warm_up: error: still not cached after the warm-up: {', '.join(left)}")
        return 1
    if not args.quiet:
        where = _kernel(WARM_UP_KERNELS[0])._cache._cache_path  # type: ignore[union-attr]
        seconds = time.perf_counter() - started
        loaded = len(WARM_UP_KERNELS) - len(missing)
        print(
            f"dac_warm_up: {len(WARM_UP_KERNELS)} kernels ready in {seconds:.1f} s "
            f"({len(missing)} compiled, {loaded} loaded from numba's cache, e.g. {where})"
        )
    return 0


if __name__ == "__main__":  # python -m dac_ros.kernel_cache (the colcon install step)
    raise SystemExit(main())
