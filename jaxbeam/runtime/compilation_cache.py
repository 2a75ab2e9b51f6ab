"""A persistent compilation cache, on by default, so that a second run of the same script or
``jaxbeam`` command does not compile its programs again.

jaxbeam's programs take seconds to compile and milliseconds to run; JAX can keep compiled
programs on disk (``jax_compilation_cache_dir``) and reuse them in a later process when the
program, the JAX version, the compiler options and the machine are the same. jaxbeam switches
this on when it is first imported, in a folder of the user's cache directory:

* ``$JAXBEAM_CACHE_DIR`` if set, else ``$XDG_CACHE_HOME/jaxbeam/xla``, else ``~/.cache/jaxbeam/xla``;
* nothing is changed when the user (or JAX's ``JAX_COMPILATION_CACHE_DIR``) already chose a
  cache folder, or when ``JAXBEAM_NO_COMPILATION_CACHE=1`` (the opt-out);
* every compiled program is written (``min_compile_time_s`` raises the bar).

The cache is a folder of files that may be deleted at any time (``jaxbeam.clear_compilation_cache``
does it); a stale or foreign entry is never used, because its key includes everything that
decides the compiled code.
"""

from __future__ import annotations

import os
import shutil
from pathlib import Path

import jax

__all__ = ["enable_compilation_cache", "disable_compilation_cache", "compilation_cache_dir",
           "clear_compilation_cache", "default_cache_dir"]

_OPT_OUT = "JAXBEAM_NO_COMPILATION_CACHE"
_set_by_jaxbeam = False


def default_cache_dir() -> Path:
    """Where jaxbeam puts the cache when nobody chose a folder (see the module docstring)."""
    if os.environ.get("JAXBEAM_CACHE_DIR"):
        return Path(os.environ["JAXBEAM_CACHE_DIR"]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or os.path.join(os.path.expanduser("~"), ".cache")
    return Path(base) / "jaxbeam" / "xla"


def compilation_cache_dir() -> str | None:
    """The folder JAX's persistent compilation cache writes to, or ``None`` when it is off."""
    return jax.config.values["jax_compilation_cache_dir"] or None  # (Config's attributes are dynamic)


def enable_compilation_cache(path: str | os.PathLike | None = None, *, min_compile_time_s: float = 0.0,
                             force: bool = False) -> str | None:
    """Turn on JAX's persistent compilation cache in ``path`` (default :func:`default_cache_dir`).

    Without ``force`` it changes nothing when a cache folder is already configured or the opt-out
    variable ``JAXBEAM_NO_COMPILATION_CACHE`` is set, and returns the folder in use (or ``None``).
    ``min_compile_time_s``: programs that compiled faster than this are not written. The default
    writes every program: a jaxbeam run compiles a hundred or more small ones besides its
    rollout (stability estimate, energies, set-up), and reading them back is several times
    faster than compiling them again."""
    global _set_by_jaxbeam
    if not force:
        if os.environ.get(_OPT_OUT, "") not in ("", "0"):
            return None
        if compilation_cache_dir() is not None:
            return compilation_cache_dir()
    if min_compile_time_s < 0:
        raise ValueError(f"min_compile_time_s must be non-negative; got {min_compile_time_s}")
    folder = Path(path).expanduser() if path is not None else default_cache_dir()
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError:  # a read-only home: run without a cache rather than fail
        return None
    jax.config.update("jax_compilation_cache_dir", str(folder))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_time_s))
    _set_by_jaxbeam = True
    return str(folder)


def disable_compilation_cache() -> None:
    """Stop reading and writing the persistent cache in this process (compiled programs already in
    memory stay)."""
    global _set_by_jaxbeam
    jax.config.update("jax_compilation_cache_dir", None)
    _set_by_jaxbeam = False
    try:  # JAX keeps the cache object it opened; drop it so the new setting takes effect
        from jax._src import compilation_cache as _cc

        _cc.reset_cache()
    except (ImportError, AttributeError):  # pragma: no cover - a JAX without reset_cache
        pass


def clear_compilation_cache(path: str | os.PathLike | None = None) -> None:
    """Delete the cache folder (default: the one in use, else :func:`default_cache_dir`)."""
    folder = Path(path) if path is not None else Path(compilation_cache_dir() or default_cache_dir())
    if folder.is_dir():
        shutil.rmtree(folder)
