"""The kernels' cache at start-up: ``dac_warm_up`` fills it (``make setup`` ran it for this
venv), the tools say when they must compile, and a signal during a cold start's compile ends
``dac_node`` cleanly (exit 0 with the summary) without spoiling what was cached.
"""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from numba.core.dispatcher import Dispatcher

from dac_ros.kernel_cache import WARM_UP_KERNELS, compiling_notice

pytestmark = pytest.mark.child

BIN = os.path.dirname(sys.executable)
#: Where the kernels live (their modules), to find every compiled one.
KERNEL_MODULES = (
    "dac_ros.kernels.affine",
    "dac_ros.kernels.gaussian",
    "dac_ros.kernels.neighbours",
    "dac_ros.kernels.som",
    "dac_ros.kernels.som_driver",
    "dac_ros.kernels.susan_kernels",
    "dac_ros.kernels.usan_vector",
    "dac_ros.attributes",
)


def _python(code: str, **env) -> str:
    """Run ``code`` in a fresh interpreter (its own numba state), outside the source tree."""
    done = subprocess.run(
        [sys.executable, "-c", code],
        env={**os.environ, **env},
        cwd="/",
        capture_output=True,
        text=True,
        timeout=300,
    )
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_the_warm_up_compiles_the_listed_kernels_and_make_setup_cached_them():
    compiled = _python(
        "import importlib\n"
        "from numba.core.dispatcher import Dispatcher\n"
        "from dac_ros.kernel_cache import uncached_kernels\n"
        "print(uncached_kernels())\n"
        "from dac_ros.pipeline import warm_up\n"
        "warm_up()\n"
        f"for m in {KERNEL_MODULES!r}:\n"
        "    for n, k in vars(importlib.import_module(m)).items():\n"
        "        if isinstance(k, Dispatcher) and k.__module__ == m and k.overloads:\n"
        "            print(f'{m}.{n}')\n"
    ).splitlines()
    assert compiled[0] == "[]"  # make setup's dac_warm_up filled this venv's cache
    # every kernel the warm-up compiles with its own cache entry is one the check looks at
    inlined_into_others = {
        name
        for name in compiled[1:]
        if _inline(name)  # compiled inside a caller; has no cache entry of its own
    }
    assert set(compiled[1:]) - inlined_into_others <= set(WARM_UP_KERNELS)
    assert len(WARM_UP_KERNELS) == len(set(WARM_UP_KERNELS)) == 26


def _inline(name: str) -> bool:
    import importlib

    module, _, function = name.rpartition(".")
    kernel = getattr(importlib.import_module(module), function)
    return isinstance(kernel, Dispatcher) and kernel.targetoptions.get("inline") == "always"


def test_an_empty_cache_lacks_every_kernel_and_the_notice_says_so(tmp_path):
    missing = _python(
        "from dac_ros.kernel_cache import uncached_kernels; print(uncached_kernels())",
        NUMBA_CACHE_DIR=str(tmp_path / "empty"),
    )
    assert missing.strip() == repr(list(WARM_UP_KERNELS))
    assert compiling_notice(list(WARM_UP_KERNELS)) == (
        "compiling the matcher's kernels (first run after install, about 80 s; 26 not in "
        "numba's cache; dac_warm_up compiles them ahead)"
    )
    assert "about 15 s; 5 not" in compiling_notice(list(WARM_UP_KERNELS[:5]))
    # without the JIT there is nothing to compile, and nothing is said
    off = _python(
        "from dac_ros.kernel_cache import uncached_kernels; print(uncached_kernels())",
        NUMBA_DISABLE_JIT="1",
        NUMBA_CACHE_DIR=str(tmp_path / "empty"),
    )
    assert off.strip() == "[]"


@pytest.mark.dds
@pytest.mark.slow
def test_signals_during_a_cold_start_end_dac_node_cleanly_and_keep_the_cache(
    tmp_path, process_output
):
    """A cold start (an empty ``NUMBA_CACHE_DIR``) signalled at three points: at the compile
    notice, after the first warm-up step, once listening; each exits 0 with the summary and
    no traceback, and each start goes on from what the last one cached. Then ``dac_warm_up``
    finds everything cached and a fifth start says nothing of compiling.
    """
    env = {**os.environ, "NUMBA_CACHE_DIR": str(tmp_path / "numba")}
    command = [os.path.join(BIN, "dac_node"), "--ros-args", "--log-level", "dac_node:=debug"]
    points = (
        ("compiling the matcher's kernels", signal.SIGTERM),
        ("kernels warmed up: faint texture", signal.SIGINT),
        ("listening on", signal.SIGTERM),
    )
    for wait_for, signum in points:
        proc = subprocess.Popen(
            command,
            env=env,
            cwd=tmp_path,
            stdout=subprocess.PIPE,
            stderr=subprocess.STDOUT,
            text=True,
        )
        output = process_output(proc)
        assert output.wait_for(wait_for, timeout=400), output.text()
        proc.send_signal(signum)
        text = output.finish(timeout=120)
        assert proc.returncode == 0, text
        assert "summary:" in text and "no pair processed" in text, text
        assert "Traceback" not in text and "Exception ignored" not in text, text
    warmed = subprocess.run(
        [os.path.join(BIN, "dac_warm_up")], env=env, capture_output=True, text=True, timeout=300
    )
    assert warmed.returncode == 0, warmed.stderr
    assert warmed.stdout.startswith("dac_warm_up: 26 kernels ready in "), warmed.stdout
    assert "(0 compiled, 26 loaded from numba's cache, e.g. " in warmed.stdout
    assert str(tmp_path / "numba") in warmed.stdout
    proc = subprocess.Popen(
        command, env=env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True
    )
    output = process_output(proc)
    assert output.wait_for("listening on"), output.text()
    proc.send_signal(signal.SIGTERM)
    text = output.finish()
    assert proc.returncode == 0 and "summary: no pair processed" in text, text
    assert "compiling" not in text, text


def _caught_signals(pid: int) -> set[int]:
    """The signals process ``pid`` has handlers for (``SigCgt`` of /proc/PID/status)."""
    for line in Path(f"/proc/{pid}/status").read_text().splitlines():
        if line.startswith("SigCgt:"):
            mask = int(line.split()[1], 16)
            return {n for n in range(1, 65) if mask >> (n - 1) & 1}
    return set()


@pytest.mark.dds
@pytest.mark.parametrize("program", ["dac_node", "dac_lifecycle_node"])
def test_a_signal_during_the_imports_ends_the_start_with_the_summary(
    tmp_path, process_output, program
):
    """SIGTERM is caught from the entry point's first statement, before rclpy, numba and
    OpenCV are imported (about a second): sent the moment the process has a SIGTERM handler,
    it ends the start with exit 0 and the summary, not by the default action (-15).
    """
    proc = subprocess.Popen(
        [os.path.join(BIN, program)],
        cwd=tmp_path,
        stdout=subprocess.PIPE,
        stderr=subprocess.STDOUT,
        text=True,
    )
    output = process_output(proc)
    while signal.SIGTERM not in _caught_signals(proc.pid):
        assert proc.poll() is None, output.text()
        time.sleep(0.001)
    proc.send_signal(signal.SIGTERM)
    text = output.finish(timeout=120)
    assert proc.returncode == 0, text
    assert "summary: stopped by SIGTERM while starting; no pair processed" in text, text
    assert "Traceback" not in text, text
