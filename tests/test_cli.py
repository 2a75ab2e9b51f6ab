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
from jaxbeam.io.results import load_results, run_to_file
from jaxbeam.io.scenefile import load_scene, save_scene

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


@pytest.mark.slow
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


@pytest.mark.slow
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
    assert "100.0%" in err and "ETA" in err
    # the closing line says what its numbers are
    line = err.strip().splitlines()[-1]
    assert line.startswith("jaxbeam run: wrote") and "31 saves" in line and "300 steps" in line
    for words in ("checks (stability estimate", "compiling", "stepping at", "steps/s", "writing the file", "of the wall time"):
        assert words in line, words
    assert np.array_equal(load_results(out)["phi"], load_results(d / "ref.h5")["phi"])
    assert main(["run", str(scene_path), "-o", str(out)]) == 2  # exists: needs --resume/--overwrite
    assert "--resume" in capsys.readouterr().err
    assert main(["info", str(EX / "P2.toml"), "--set", "rod.n_elements=5"]) == 0
    o = capsys.readouterr().out
    assert "magneto-elastic number" in o and "4" in o.split("magneto-elastic number")[1][:40]
    assert "5.596" in o and "suggested" in o and "dt_max" in o
    assert main(["plot", str(out), "-o", str(tmp_path / "pics"), "--vtk", "--frames", "5"]) == 0
    for f in ("snapshots.png", "tip.png", "energies.png", "strains.png", "rod.gif", "vtk/rod.pvd"):
        assert (tmp_path / "pics" / f).stat().st_size > 0
    assert (tmp_path / "pics" / "vtk" / "rod_00030.vtp").exists()


def _one_paragraph(err, *words):
    """stderr of a failed command: one paragraph (no blank line), no traceback, the given words."""
    text = err.strip()
    assert text and "Traceback" not in text and "\n\n" not in text, text
    assert text.startswith("jaxbeam "), text
    for w in words:
        assert w in text, (w, text)
    return text


def test_cli_bad_inputs_end_in_one_paragraph(tiny, tmp_path, capsys):
    _, scene_path, _, _ = tiny
    bad = tmp_path / "bad.toml"
    bad.write_text((EX / "P1.toml").read_text().replace("length = 0.05", "length = -0.05"))
    no_e = tmp_path / "noE.toml"
    no_e.write_text("\n".join(l for l in (EX / "P1.toml").read_text().splitlines() if not l.startswith("E = ")))
    cases = [
        (["info", str(tmp_path / "missing.toml")], 2, ("no such scene file", "missing.toml")),
        (["info", str(tmp_path)], 2, ("is a folder",)),
        (["info", str(tmp_path / "scene.yaml")], 2, ("no such scene file",)),
        (["info", str(bad)], 2, ("rod.length",)),
        (["info", str(scene_path), "--set", "rod.n_elements"], 2, ("KEY=VALUE",)),
        (["info", str(scene_path), "--set", "rod.n_elements=five"], 2, ("not a TOML value",)),
        (["plot", str(tmp_path / "nothing.h5"), "-o", str(tmp_path / "p")], 2, ("no such results file",)),
        (["plot", str(scene_path), "-o", str(tmp_path / "p")], 2, ("is not a results file",)),
        (["run", str(scene_path), "-o", str(tmp_path / "no" / "dir" / "r.h5")], 2, ("does not exist",)),
        (["run", str(scene_path), "-o", str(tmp_path)], 2, ("is a folder",)),
    ]
    for argv, code, words in cases:
        assert main(argv) == code, argv
        _one_paragraph(capsys.readouterr().err, *words)
    # a required key missing is reported once, with its unit
    assert main(["info", str(no_e)]) == 2
    err = _one_paragraph(capsys.readouterr().err, "1 problem(s)", "rod.material.E", "in Pa")
    assert err.count("rod.material.E") == 1
    # --debug: the exception itself
    with pytest.raises(Exception, match="missing.toml"):
        main(["--debug", "info", str(tmp_path / "missing.toml")])
    with pytest.raises(Exception, match="rod.length"):
        main(["info", str(bad), "--debug"])


def test_cli_process_exit_status_and_traceback_only_with_debug(tmp_path):
    # the console script's view: exit status and stderr of a separate process (fails before JAX loads)
    run = lambda *a: subprocess.run([sys.executable, "-m", "jaxbeam.cli", *a], capture_output=True, text=True, timeout=120)
    p = run("info", str(tmp_path / "missing.toml"))
    assert p.returncode == 2 and p.stderr.count("\n") == 1
    _one_paragraph(p.stderr, "no such scene file")
    p = run("--debug", "info", str(tmp_path / "missing.toml"))
    assert p.returncode != 0 and "Traceback" in p.stderr


def test_cli_unstable_step_and_failed_run_name_the_scene_keys(tiny, tmp_path, capsys):
    _, scene_path, _, _ = tiny
    out = tmp_path / "u.h5"
    assert main(["run", str(scene_path), "-o", str(out), "-q", "--set", "integrator.dt=1e-4"]) == 2
    _one_paragraph(capsys.readouterr().err, "exceeds the explicit stability estimate", "integrator.dt",
                   "integrator.options.check_stability = false", 'integrator.kind = "generalized_alpha"')
    assert not out.exists()  # refused before a file is written
    # with the check off the explicit step blows up: the failure names the step and the key
    assert main(["run", str(scene_path), "-o", str(out), "-q", "--set", "integrator.dt=1e-4",
                 "--set", "integrator.options.check_stability=false"]) == 1
    err = _one_paragraph(capsys.readouterr().err, "the simulation failed", "at step", "integrator.dt", str(out))
    assert "throw=False" not in err


def test_cli_failed_static_solve_names_the_options(tiny, capsys, monkeypatch):
    import jaxbeam.statics as st

    _, scene_path, _, _ = tiny

    def fails(scene, **kw):
        raise st.StaticSolveError(
            "load continuation did not converge: reached load factor 0.25 of the requested level (residual 0.3, "
            "40 Newton iterations). Try a better initial guess (init=), a smaller first_step, more max_steps, "
            "continuation='arclength' (limit points, sharp turns of the path), or a finer mesh; pass "
            "raise_on_failure=False to get the partial result.")

    monkeypatch.setattr(st, "solve_static", fails)
    assert main(["static", str(scene_path)]) == 1
    err = _one_paragraph(capsys.readouterr().err, "no equilibrium found", "--first-step", "--max-steps",
                         "--continuation arclength")
    assert "raise_on_failure" not in err and "init=" not in err


@pytest.mark.slow
def test_cli_static_summary_results_and_pictures(tmp_path, capsys):
    """A cantilever under its weight (P1, N = 5): the summary's reaction at the clamp carries the
    whole weight m·g (force balance of the discrete rod) and the tip sags below the axis."""
    import h5py

    out, pics = tmp_path / "st.h5", tmp_path / "pics"
    rc = main(["static", str(EX / "P1.toml"), "--set", "rod.n_elements=5", "-o", str(out), "--plot", str(pics)])
    o = capsys.readouterr().out
    assert rc == 0, o
    for words in ("converged", "Newton iterations", "residual", "tip position", "reaction at the left end (clamped)",
                  "stability", "stable"):
        assert words in o, words
    line = next(l for l in o.splitlines() if "reaction at the left end" in l)
    fz = float(line.split("force [")[1].split("]")[0].split(",")[2])
    mass = 2000.0 * np.pi * 1e-3**2 * 0.05
    np.testing.assert_allclose(fz, mass * 9.81, rtol=2e-5)  # printed to 5 digits
    tip = [float(x) for x in next(l for l in o.splitlines() if "tip position" in l).split("[")[1].split("]")[0].split(",")]
    assert tip[2] < 0 and 0 < tip[0] < 0.05
    r = load_results(out)
    assert r.attrs["kind"] == "static" and len(r.ts) == 1 and r.attrs["stability"] > 0
    np.testing.assert_allclose(r["phi"][0, -1], tip, rtol=1e-4, atol=1e-9)
    assert r["stats/iterations"][0] > 0 and bool(r["stats/converged"][0])
    with h5py.File(out) as f:
        assert f.attrs["format"] == "jaxbeam-results"
    for f in ("snapshots.png", "strains.png"):
        assert (pics / f).stat().st_size > 0
    # the results file of a static solve is a results file: `jaxbeam plot` draws it
    assert main(["plot", str(out), "-o", str(tmp_path / "again")]) == 0
    assert (tmp_path / "again" / "snapshots.png").exists()


def test_cli_info_says_damping_lowers_the_explicit_step(tmp_path, capsys):
    """Kelvin–Voigt damping with a 5 % first-mode ratio (α = 2ζ₁/ω₁): the explicit limit drops
    by the factor of the damped Störmer–Verlet bound 1/(√(1+ζ²) − ζ) at ω_max, and info says so."""
    argv = ["info", str(EX / "P2.toml"), "--set", "rod.n_elements=5"]
    assert main(argv) == 0
    plain = capsys.readouterr().out
    assert "Kelvin–Voigt" not in plain
    w1 = 2 * np.pi * 5.596
    alpha = 2 * 0.05 / w1
    assert main(argv + ["--set", 'damping.kind="kelvin_voigt"', "--set", f"damping.alpha={alpha!r}"]) == 0
    o = capsys.readouterr().out
    line = next(l for l in o.splitlines() if "Kelvin–Voigt damping lowers the explicit stable step" in l)
    assert "generalized_alpha" in line and "ζ₁ = α·ω₁/2 = 0.05" in line
    factor = float(line.split("step ")[1].split("×")[0])
    undamped = float(line.split("dt_max ≈ ")[1].split(" s")[0])
    omega = 0.9 * 2 / undamped
    zeta = 0.5 * omega * alpha
    np.testing.assert_allclose(factor, 1 / (np.sqrt(1 + zeta**2) - zeta), rtol=1e-2)  # both printed to 3 digits
    assert factor > 10
    assert 'suggested: integrator.kind = "generalized_alpha"' in o
