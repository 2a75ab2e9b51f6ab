import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # dense eigh ~100x slower with threaded BLAS on 2 shared cores
if "PYTEST_XDIST_WORKER" in os.environ and "xla_cpu_multi_thread_eigen" not in os.environ.get("XLA_FLAGS", ""):
    # one worker per core: Eigen's intra-op threads only oversubscribe them (heaviest tests 10–30 % faster)
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()

if "xla_backend_optimization_level" not in os.environ.get("XLA_FLAGS", ""):
    # the suite's time is mostly compilation of small programs: LLVM at -O0 compiles them faster
    # than it loses in run time (a second-order derivative test 97 → 78 s, tests/test_dynamics.py
    # 211 → 186 s, one core each)
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_backend_optimization_level=0").strip()

if "xla_cpu_use_fusion_emitters" not in os.environ.get("XLA_FLAGS", ""):
    # as jaxbeam compiles its own programs (jaxbeam.xla_options): the classic LLVM emitters compile
    # the suite's programs faster (tests/test_gradients.py 79 → 51 s on one core)
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_use_fusion_emitters=false").strip()

import jax

jax.config.update("jax_enable_x64", True)

import gc  # noqa: E402

import pytest  # noqa: E402


@pytest.fixture(autouse=True, scope="module")
def _release_compiled_programs():
    """Drop every compiled program when a test module ends. Each XLA:CPU executable holds its
    machine code in many memory mappings; one xdist worker running a dozen modules kept ~30 000
    of them per two modules and crashed in the compiler (segfault or abort) once it reached the
    kernel's limit of 65 530 (``vm.max_map_count``)."""
    yield
    jax.clear_caches()
    gc.collect()
