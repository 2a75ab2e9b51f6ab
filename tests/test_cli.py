"""Results files, chunked/resumed runs (with a real SIGKILL), and the command line end to end."""

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from jaxbeam import simulate
from jaxbeam.cli import main
from jaxbeam.results import load_results, run_to_file
from jaxbeam.scenefile import load_scene, save_scene

EX = Path(__file__).resolve().parents[1] / "examples" / "scenes"
TINY = {"rod.n_elements": 5, "output.t_end": 0.003, "output.save_interval": 1e-4, "output.chunk_saves": 5}
KEYS = ("ts", "phi", "R", "v", "omega", "energy/total", "energy/elastic", "stats/residual")


@pytest.fixture(scope="module")
def tiny(tmp_path_factory):
    d = tmp_path_factory.mktemp("tiny")
    spec = load_scene(EX / "P2.toml").replace(**TINY)
    path = save_scene(spec, d / "tiny.toml")
    ref = run_to_file(spec, d / "ref.h5", min_chunk_seconds=0)  # fixed chunks of chunk_saves
    return spec, path, d, ref


def test_results_file_contents(tiny):
    spec, _, d, info = tiny
    r = load_results(d / "ref.h5")
    assert r.complete and len(r.ts) == 31 and info.n_chunks == 6
    assert r["phi"].shape == (31, 6, 3) and r["R"].shape == (31, 6, 3, 3) and r["phi"].dtype == np.float64
    assert r.spec() == spec and "jax" in r.attrs["versions"] and "units" in r.attrs
    assert np.all(r["stats/converged"])
    # chunked == one uninterrupted simulate call (ExplicitLGVI's aux is recomputed from the state)
    scene, integ, rs = spec.build()
    sol = simulate(scene, integ, t1=rs.t_end, ts=rs.save_times)
    for k in ("phi", "R", "v", "omega"):
        b = np.asarray(getattr(sol.states, k))
        np.testing.assert_allclose(r[k], b, rtol=1e-12, atol=1e-12 * np.max(np.abs(b)))


def test_two_identical_runs_identical(tiny, tmp_path):
    spec, _, d, _ = tiny
    run_to_file(spec, tmp_path / "again.h5")
    a, b = load_results(d / "ref.h5"), load_results(tmp_path / "again.h5")
    for k in KEYS:
        assert np.array_equal(a[k], b[k]) and a[k].dtype == b[k].dtype


def test_npz_fallback_matches(tiny, tmp_path):
    spec, _, d, _ = tiny
    run_to_file(spec, tmp_path / "r.npz", fmt="npz")
    a, b = load_results(d / "ref.h5"), load_results(tmp_path / "r.npz")
    assert b.complete
    for k in KEYS:
        assert np.array_equal(a[k], b[k])


def test_sigkill_then_resume_matches_uninterrupted(tiny, tmp_path):
    spec, scene_path, d, _ = tiny
    out, log = tmp_path / "killed.h5", tmp_path / "stderr.txt"
    with open(log, "w") as err:
        proc = subprocess.Popen([sys.executable, "-m", "jaxbeam.cli", "run", str(scene_path), "-o", str(out), "--pause", "1.0"],
                                stderr=err, stdout=subprocess.DEVNULL, cwd=tmp_path)
        try:
            deadline = time.time() + 120
            while time.time() < deadline and proc.poll() is None:
                if " 33.3%" in log.read_text():  # two of six chunks written
                    break
                time.sleep(0.05)
            assert proc.poll() is None, log.read_text()
            os.kill(proc.pid, signal.SIGKILL)
            proc.wait()
        finally:
            if proc.poll() is None:
                proc.kill()
    partial = load_results(out)
    assert not partial.complete and 1 < len(partial.ts) < 31
    info = run_to_file(spec, out, resume=True)
    assert info.complete and info.resumed_from == len(partial.ts)
    a, b = load_results(d / "ref.h5"), load_results(out)
    for k in KEYS:
        assert a[k].dtype == b[k].dtype
        np.testing.assert_allclose(b[k], a[k], rtol=1e-12, atol=1e-300)
    # a complete file resumes to itself
    assert run_to_file(spec, out, resume=True).complete


def test_chunk_lengths_and_resume_leave_implicit_results_unchanged(tmp_path):
    """Generalized-α carries algorithmic accelerations between steps: chunked runs pass them from
    chunk to chunk (and a resume reads them from the file), so chunk lengths — fixed, adaptive or
    cut by a crash — do not change a single bit of the trajectory."""
    import h5py

    spec = load_scene(EX / "P2.toml").replace(**TINY, **{"integrator.kind": "generalized_alpha", "integrator.dt": 1e-4})
    a = run_to_file(spec, tmp_path / "a.h5", min_chunk_seconds=0)
    b = run_to_file(spec, tmp_path / "b.h5", chunk_saves=2, min_chunk_seconds=0)
    assert a.n_chunks == 6 and b.n_chunks == 15
    ra, rb = load_results(tmp_path / "a.h5"), load_results(tmp_path / "b.h5")
    for k in KEYS:
        assert np.array_equal(ra[k], rb[k]), k
    with h5py.File(tmp_path / "a.h5", "r") as f:
        assert int(f.attrs["aux_n"]) == 31 and "aux/0" in f
    # a partial file (the first 15 saves, as a crash would leave it) resumes bit for bit from the
    # accelerations written with its last chunk
    run_to_file(spec.replace(**{"output.t_end": 0.0015}), tmp_path / "c.h5", min_chunk_seconds=0)
    with h5py.File(tmp_path / "c.h5", "a") as f:
        f.attrs["scene_text"] = load_results(tmp_path / "a.h5").attrs["scene_text"]
        f.attrs["complete"] = False
    run_to_file(spec, tmp_path / "c.h5", resume=True)
    rc = load_results(tmp_path / "c.h5")
    for k in KEYS:
        assert np.array_equal(rc[k], ra[k]), k


def test_resume_refuses_other_scene(tiny):
    spec, _, d, _ = tiny
    with pytest.raises(ValueError, match="different scene"):
        run_to_file(spec.replace(**{"drag.c": 0.5}), d / "ref.h5", resume=True)


def test_cli_run_info_plot(tiny, tmp_path, capsys):
    spec, scene_path, d, _ = tiny
    out = tmp_path / "cli.h5"
    assert main(["run", str(scene_path), "-o", str(out)]) == 0
    err = capsys.readouterr().err
    assert "100.0%" in err and "ETA" in err and "overhead" in err
    assert np.array_equal(load_results(out)["phi"], load_results(d / "ref.h5")["phi"])
    assert main(["run", str(scene_path), "-o", str(out)]) == 2  # exists: needs --resume/--overwrite
    assert main(["info", str(EX / "P2.toml"), "--set", "rod.n_elements=5"]) == 0
    o = capsys.readouterr().out
    assert "magneto-elastic number" in o and "4" in o.split("magneto-elastic number")[1][:40]
    assert "5.596" in o and "suggested" in o and "dt_max" in o
    assert main(["plot", str(out), "-o", str(tmp_path / "pics"), "--vtk", "--frames", "5"]) == 0
    for f in ("snapshots.png", "tip.png", "energies.png", "strains.png", "rod.gif", "vtk/rod.pvd"):
        assert (tmp_path / "pics" / f).stat().st_size > 0
    assert (tmp_path / "pics" / "vtk" / "rod_00030.vtp").exists()


def test_cli_bad_scene_and_static(tmp_path, capsys):
    bad = tmp_path / "bad.toml"
    bad.write_text((EX / "P1.toml").read_text().replace("length = 0.05", "length = -0.05"))
    assert pytest.raises(SystemExit, main, ["info", str(bad)]).value.code == 2
    assert "rod.length" in capsys.readouterr().err
    import jaxbeam

    rc = main(["static", str(EX / "P1.toml"), "--set", "rod.n_elements=5"])
    if not hasattr(jaxbeam, "solve_static"):
        assert rc == 3 and "solve_static" in capsys.readouterr().err
