import os

os.environ.setdefault("OPENBLAS_NUM_THREADS", "1")  # dense eigh ~100x slower with threaded BLAS on 2 shared cores

import jax

jax.config.update("jax_enable_x64", True)
