"""The core's compiled kernels (numba), apart from the modules that read like the paper.

* :mod:`dac_ros.kernels.som_state`: the state the DAC kernels work on, as named tuples (a
  map's weights, lattice grid, gate and displacement field; the schedules; the learning rule)
  and the NumPy code that builds it.
* :mod:`dac_ros.kernels.som`: the DAC kernels (winner search, eq. 1-2 updates, the coupled
  half epoch).
* :mod:`dac_ros.kernels.susan_kernels`: the SUSAN kernels (USAN moments, corner response,
  non-maximum suppression, edge thinning, spacing).
* :mod:`dac_ros.kernels.usan_vector`: SUSAN's corner test 64 pixels at a time (LLVM vector
  IR); :mod:`dac_ros.kernels.gaussian`: the detector's pre-smoothing, OpenCV's fixed-point
  Gaussian recomputed.

These modules are internal to the core: :mod:`dac_ros.dac` and :mod:`dac_ros.susan` are the
API. Every kernel has a plain NumPy counterpart that the tests compare it with
(:mod:`dac_ros.dac_reference`, ``test_susan.py``), and the kernel tests also run with
``NUMBA_BOUNDSCHECK=1`` and without JIT.
"""
