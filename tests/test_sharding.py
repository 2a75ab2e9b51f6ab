"""Batches sharded over devices (jaxbeam.sharding): results equal the unsharded vmap.

The pytest process has already initialised JAX with one CPU device, so the multi-device checks run
in subprocesses started with ``XLA_FLAGS=--xla_force_host_platform_device_count=K`` in their
environment (set before JAX is imported): 6 rollouts (N = 6, 200 steps) on 4 devices, which pads
the batch to 8, and 6 loss-and-gradient samples; then two processes on 127.0.0.1, each with 2 CPU
devices, joined by ``init_distributed`` into one cluster of 4 devices, run the same 6 rollouts
sharded over both and must reproduce the single-process results."""

import json
import os
import socket
import subprocess
import sys
import textwrap

import jax.numpy as jnp
import numpy as np
import pytest

import jaxbeam as jb
from jaxbeam import sharding

TIMEOUT = 240  # s, per subprocess

COMMON = textwrap.dedent("""
    import json, sys
    import jax
    jax.config.update("jax_enable_x64", True)
    import equinox as eqx
    import jax.numpy as jnp
    import numpy as np
    import jaxbeam as jb
    from jaxbeam import sharding as sh

    N, DT, STEPS, B = 6, 2e-5, 200, 6
    T1 = STEPS * DT
    TS = [STEPS // 2 * DT, T1]
    scene, _ = jb.case_scene("P1", N)
    integ = jb.ExplicitLGVI(dt=DT, check_stability=False)
    gravity = jnp.array([0.0, 0.0, -9.81]) * (1.0 + 0.1 * jnp.arange(B))[:, None]
    gravity = gravity.at[:, 1].set(0.5 * jnp.arange(B))
    scenes = jax.vmap(lambda g: eqx.tree_at(lambda s: s.gravity, scene, g))(gravity)
    W = jnp.array([0.3, -0.7, 1.1])

    def loss(s):  # EI profile -> weighted tip position after 200 steps
        sc = eqx.tree_at(lambda x: x.rod, scene, scene.rod.with_(K=scene.rod.K * s[:, None]))
        return jnp.sum(jb.simulate(sc, integ, t1=T1, checkpoint=jb.checkpointing.NoCheckpoint()).tip[-1] * W) / 0.05

    S = (1.0 + 0.05 * jnp.arange(B))[:, None] * (1.0 + 0.3 * jnp.linspace(0, 1, N))[None]
""")

SINGLE = COMMON + textwrap.dedent("""
    assert jax.device_count() == 4, jax.devices()
    sol = sh.batch_simulate(scenes, integ, t1=T1, ts=TS, checkpoint=jb.checkpointing.NoCheckpoint())
    ref = jax.jit(jax.vmap(lambda s: jb.simulate(s, integ, t1=T1, ts=TS, checkpoint=jb.checkpointing.NoCheckpoint(), throw=False)))(scenes)
    shards = sorted({d.id for d in jax.tree.leaves(sh.ShardedMap(lambda s: s.gravity).prepare(scenes)[0])[0].devices()})
    v, g = sh.batch_value_and_grad(loss, S)
    v_ref, g_ref = jax.jit(jax.vmap(jax.value_and_grad(loss)))(S)
    try:
        sh.sharded_map(lambda x: x, jnp.arange(6.0), pad=False)
        nopad = "no error"
    except ValueError as e:
        nopad = str(e)
    json.dump({"tip": np.asarray(sol.tip).tolist(), "tip_ref": np.asarray(ref.tip).tolist(),
               "R": np.asarray(sol.states.R).tolist(), "R_ref": np.asarray(ref.states.R).tolist(),
               "failed": np.asarray(sol.failed_step).tolist(), "devices_used": shards,
               "v": np.asarray(v).tolist(), "v_ref": np.asarray(v_ref).tolist(),
               "g": np.asarray(g).tolist(), "g_ref": np.asarray(g_ref).tolist(), "nopad": nopad},
              open(sys.argv[1], "w"))
""")

WORKER = textwrap.dedent("""
    import sys
    pid, port, out = int(sys.argv[1]), sys.argv[2], sys.argv[3]
    from jaxbeam import sharding as _sh
    info = _sh.init_distributed(f"127.0.0.1:{port}", 2, pid, cpu_devices=2, initialization_timeout=60)
""") + COMMON + textwrap.dedent("""
    from jax.experimental import multihost_utils
    assert info == {"process_index": pid, "process_count": 2, "local_device_count": 2, "device_count": 4}, info
    # process-local data -> one global array -> gathered on every process
    mesh = sh.batch_mesh()
    local = np.arange(4.0).reshape(2, 2) + 10 * pid
    glob = jax.make_array_from_process_local_data(jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch")), local)
    gathered = multihost_utils.process_allgather(glob, tiled=True)
    # the sweep: 6 rollouts sharded over the 4 devices of both processes (padded to 8)
    sol = sh.batch_simulate(scenes, integ, t1=T1, ts=TS, checkpoint=jb.checkpointing.NoCheckpoint())
    json.dump({"info": info, "global_shape": list(glob.shape), "gathered": np.asarray(gathered).tolist(),
               "tip": np.asarray(sol.tip).tolist(), "R": np.asarray(sol.states.R).tolist()}, open(out, "w"))
    jax.distributed.shutdown()
""")


def _env(n_devices):
    env = dict(os.environ)
    env["XLA_FLAGS"] = (env.get("XLA_FLAGS", "") + f" --xla_force_host_platform_device_count={n_devices}").strip()
    env["JAX_PLATFORMS"] = "cpu"
    env.setdefault("JAXBEAM_CASES", str(jb.cases_dir()))
    return env


def _check(proc, timeout=TIMEOUT):
    try:
        out, err = proc.communicate(timeout=timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, err = proc.communicate()
        pytest.fail(f"subprocess timed out after {timeout} s:\n{err[-3000:]}")
    assert proc.returncode == 0, err[-3000:]


@pytest.fixture(scope="module")
def single(tmp_path_factory):
    path = tmp_path_factory.mktemp("shard") / "single.json"
    proc = subprocess.Popen([sys.executable, "-c", SINGLE, str(path)], env=_env(4), text=True,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE)
    _check(proc)
    return {k: (np.asarray(v) if isinstance(v, list) else v) for k, v in json.loads(path.read_text()).items()}


@pytest.mark.slow
def test_sharded_rollouts_equal_unsharded(single):
    """6 rollouts on 4 devices (padded to 8, padding sliced off) equal jax.vmap on one device."""
    assert single["tip"].shape == (6, 2, 3)
    assert list(single["devices_used"]) == [0, 1, 2, 3]
    np.testing.assert_allclose(single["tip"], single["tip_ref"], rtol=1e-12, atol=0)
    np.testing.assert_allclose(single["R"], single["R_ref"], rtol=1e-12, atol=1e-15)
    assert np.all(single["failed"] == -1)
    assert not np.allclose(single["tip"][0], single["tip"][-1])  # the samples differ
    assert "not a multiple" in single["nopad"]


def test_sharded_value_and_grad_equal_unsharded(single):
    assert single["g"].shape == (6, 6)
    np.testing.assert_allclose(single["v"], single["v_ref"], rtol=1e-12)
    np.testing.assert_allclose(single["g"], single["g_ref"], rtol=1e-12, atol=1e-12 * np.abs(single["g_ref"]).max())


def _free_port():
    with socket.socket(socket.AF_INET, socket.SOCK_STREAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


def test_two_processes_share_one_sweep(single, tmp_path):
    """Two processes × 2 CPU devices on 127.0.0.1 = one mesh of 4; the sharded sweep matches."""
    port = _free_port()
    outs = [tmp_path / f"p{i}.json" for i in range(2)]
    procs = [subprocess.Popen([sys.executable, "-c", WORKER, str(i), str(port), str(outs[i])], env=_env(2),
                              text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE) for i in range(2)]
    try:
        for p in procs:
            _check(p)
    finally:
        for p in procs:
            if p.poll() is None:
                p.kill()
    for i, path in enumerate(outs):
        r = json.loads(path.read_text())
        assert r["info"]["process_index"] == i and r["info"]["device_count"] == 4
        assert r["global_shape"] == [4, 2]
        np.testing.assert_array_equal(r["gathered"], [[0, 1], [2, 3], [10, 11], [12, 13]])
        np.testing.assert_allclose(np.asarray(r["tip"]), single["tip_ref"], rtol=1e-12, atol=0)
        np.testing.assert_allclose(np.asarray(r["R"]), single["R_ref"], rtol=1e-12, atol=1e-15)


def test_in_process_helpers():
    """One device here: padding logic, stack/broadcast, error messages (cheap, no rollouts)."""
    x = jnp.arange(5.0)
    np.testing.assert_array_equal(sharding.sharded_map(lambda a: {"sq": a**2, "k": 3}, x)["sq"], x**2)
    batch = sharding.stack([{"a": jnp.ones(2), "n": 1}, {"a": jnp.zeros(2), "n": 1}])
    assert batch["a"].shape == (2, 2) and batch["n"] == 1 and sharding.batch_size(batch) == 2
    assert sharding.batch_size(sharding.broadcast(jb.case_scene("P1", 4)[0], 3)) == 3
    with pytest.raises(ValueError, match="leading batch axis"):
        sharding.batch_size({"a": jnp.ones(2), "b": jnp.ones(3)})
