"""The persistent compilation cache: on by default in the user's cache folder, respected when the
user chose one, off with ``JAXBEAM_NO_COMPILATION_CACHE=1``, and a second process reads the
programs the first one wrote (counted by JAX's own cache-hit events, not by timing)."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]

CHILD = textwrap.dedent("""
    import json, jax
    from jax._src import monitoring
    hits = []
    monitoring.register_event_listener(lambda name, **kw: hits.append(name))
    import jaxbeam as jb
    import jaxbeam.runtime.xla_options  # switches the cache on (or not), as any jaxbeam program does
    from jaxbeam.runtime import compilation_cache as cc
    scene, _ = jb.case_scene("P1", 4)
    sol = jb.simulate(scene, jb.ExplicitLGVI(dt=1e-5), t1=1e-4)
    jax.block_until_ready(sol.tip)
    print(json.dumps({"dir": cc.compilation_cache_dir(),
                      "hits": hits.count("/jax/compilation_cache/cache_hits"),
                      "misses": hits.count("/jax/compilation_cache/cache_misses")}))
""")


def _child(env_extra):
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAXBEAM_", "JAX_COMPILATION_CACHE"))}
    env.update(env_extra)
    out = subprocess.run([sys.executable, "-c", CHILD], capture_output=True, text=True, env=env, cwd=ROOT,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_second_process_reads_the_first_ones_programs(tmp_path):
    first = _child({"JAXBEAM_CACHE_DIR": str(tmp_path)})
    assert first["dir"] == str(tmp_path) and first["misses"] > 0
    assert any(tmp_path.iterdir())
    second = _child({"JAXBEAM_CACHE_DIR": str(tmp_path)})
    assert second["hits"] >= first["misses"] > 0 and second["misses"] == 0


def test_opt_out_and_user_choice(tmp_path):
    off = _child({"JAXBEAM_CACHE_DIR": str(tmp_path / "a"), "JAXBEAM_NO_COMPILATION_CACHE": "1"})
    assert off["dir"] is None and off["hits"] == 0 and not (tmp_path / "a").exists()
    mine = _child({"JAXBEAM_CACHE_DIR": str(tmp_path / "b"), "JAX_COMPILATION_CACHE_DIR": str(tmp_path / "mine")})
    assert mine["dir"] == str(tmp_path / "mine") and not (tmp_path / "b").exists()


def test_default_folder_and_disable(tmp_path, monkeypatch):
    from jaxbeam.runtime import compilation_cache as cc
    monkeypatch.delenv("JAXBEAM_CACHE_DIR", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path))
    assert cc.default_cache_dir() == tmp_path / "jaxbeam" / "xla"
    before = cc.compilation_cache_dir()
    try:
        assert cc.enable_compilation_cache(tmp_path / "c", force=True) == str(tmp_path / "c")
        assert cc.compilation_cache_dir() == str(tmp_path / "c")
        cc.disable_compilation_cache()
        assert cc.compilation_cache_dir() is None
        cc.clear_compilation_cache(tmp_path / "c")
        assert not (tmp_path / "c").exists()
    finally:
        cc.disable_compilation_cache()
        if before is not None:
            cc.enable_compilation_cache(before, force=True)
