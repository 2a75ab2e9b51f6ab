import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # threaded BLAS oversubscribes the cores xdist's workers already use (dense eigh slows badly)
if "PYTEST_XDIST_WORKER" in os.environ and "xla_cpu_multi_thread_eigen" not in os.environ.get("XLA_FLAGS", ""):
    # one worker per core: Eigen's intra-op threads only oversubscribe them
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()

if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    # the suite's time is mostly compilation of small programs: LLVM at -O0 compiles them faster
    # than it loses in run time (programs a test runs many times opt in to -O2: tests/helpers.py)
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

if "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
    # as jaxbeam compiles its own programs (jaxbeam.runtime.xla_options): the classic LLVM emitters compile
    # the suite's programs faster
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").strip()

import jax

jax.config.update("jax_enable_x64", True)

import gc  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop every compiled program when a test module ends. Each XLA:CPU executable holds its
    machine code in many memory mappings; an xdist worker that runs a dozen modules would
    otherwise reach the kernel's limit (``vm.max_map_count``, 65 530 by default) and crash in the
    compiler."""
    yield
    jax.clear_caches()
    gc.collect()
