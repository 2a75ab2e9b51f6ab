import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # dense eigh ~100x slower with threaded BLAS on 2 shared cores
if "PYTEST_XDIST_WORKER" in os.environ and "xla_cpu_multi_thread_eigen" not in os.environ.get("XLA_FLAGS", ""):
    # one worker per core: Eigen's intra-op threads only oversubscribe them (heaviest tests 10–30 % faster)
    os.environ["XLA_FLAGS"] = (os.environ.get("XLA_FLAGS", "") + " --xla_cpu_multi_thread_eigen=false").strip()

import jax

jax.config.update("jax_enable_x64", True)
