"""The manual's runnable material runs: every script in ``examples/`` at a small size (through the
command-line flags each already has), the README's example as ``examples/quickstart.py``
verbatim, and the scene-file reference against the schema that ``jaxbeam.io.scenefile`` checks."""

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
EXAMPLES = ROOT / "examples"

#: example -> (arguments for a small run, files it must write under ``--out``). Sizes: N = 6
#: elements, two optimiser iterations (the compiled loss-and-gradient is what is checked); the
#: explicit step stays below the rotary-shear bound, which does not grow on coarse meshes.
SMALL = {
    "cantilever_p1_p2": (["--n", "6", "--dt", "2e-5"], ["p1_p2_shapes.png", "p1_p2_energy.png"]),
    "design_steering": (["--n", "6", "--iters", "2"], ["design_steering.png", "design_steering.json"]),
    "design_magnet_path": (["--n", "6", "--iters", "2"], ["design_magnet_path.png", "design_magnet_path.json"]),
    "design_stiffness": (["--n", "6", "--iters", "2"], ["design_stiffness.png", "design_stiffness.json"]),
    "design_magnetisation": (["--n", "6", "--iters", "2"], ["design_magnetisation.png", "design_magnetisation.json"]),
    "identify_material": (["--n", "6", "--iters", "2"], ["identify_material.png", "identify_material.json"]),
    "inverse_statics": (["--n", "6", "--iters", "2"], ["inverse_statics.png", "inverse_statics_field.json",
                                                       "inverse_statics_path.json", "inverse_statics_stiffness.json"]),
    "multistart_search": (["--n", "6", "--iters", "2", "--grid", "2"], ["multistart_search.png", "multistart_search.json"]),
    "design_coil_currents": (["--n", "6", "--iters", "2"], ["design_coil_currents.png", "design_coil_currents.json"]),
    "catheter_navigation": (["--n", "6", "--iters", "2", "--t1", "0.2", "--branch", "left"],
                            ["catheter_navigation.png", "catheter_navigation.gif", "catheter_navigation.json"]),
    "quickstart": ([], []),  # the README's example as it stands (N = 20); writes quickstart.png into its folder
}


def _python_block(text):
    m = re.search(r"```python\n(.*?)```", text, re.S)
    assert m, "no python code block"
    return m.group(1)


def test_every_example_is_run():
    scripts = {p.stem for p in EXAMPLES.glob("*.py") if not p.stem.startswith("_")}
    assert scripts <= set(SMALL), f"examples without a small run here: {sorted(scripts - set(SMALL))}"


def test_readme_example_is_the_quickstart_script():
    block = _python_block((ROOT / "README.md").read_text(encoding="utf-8"))
    assert block in (EXAMPLES / "quickstart.py").read_text(encoding="utf-8")
    assert len(block.strip().splitlines()) <= 35


def test_scene_file_page_example_builds():
    import jax

    jax.config.update("jax_enable_x64", True)
    from jaxbeam.io.scenefile import loads_scene

    page = (ROOT / "docs" / "scene_files.md").read_text(encoding="utf-8")
    toml = re.search(r"```toml\n(.*?)```", page, re.S).group(1)
    scene, integrator, run = loads_scene(toml).build()
    assert scene.left.motion is not None  # the page's example: a keyframed moving base
    assert float(abs(scene.rod.kappa0).max()) > 0  # and a curved rest shape
    assert run.t_end == 0.2


def test_scene_file_page_names_every_key():
    """Every kind and table key that the schema accepts is named on the reference page."""
    from jaxbeam.io import scenefile as sf
    page = (ROOT / "docs" / "scene_files.md").read_text(encoding="utf-8")
    names = set(sf._TOP) | set(sf.INTEGRATORS) | set(sf._MODELS) | set(sf._REST) | set(sf._SECTIONS)
    names |= set(sf._FIELDS) | set(sf._LOADS) | set(sf._BCS)
    for table in (sf._REST, sf._BCS):
        for keys in table.values():
            names |= set(keys)
    for keys in sf._SECTIONS.values():
        names |= set(keys)
    for req, opt in sf._FIELDS.values():
        names |= set(req) | set(opt)
    for vec, opt in sf._LOADS.values():
        names |= {vec} | set(opt)
    for req, opt in getattr(sf, "_OBSTACLES", {}).items():  # contact obstacles: kinds and keys
        names |= {req} | set(opt[0]) | set(opt[1])
    missing = sorted(n for n in names if not re.search(rf"\b{re.escape(n)}\b", page))
    assert not missing, f"docs/scene_files.md does not name {missing}"


@pytest.mark.slow
@pytest.mark.parametrize("name", sorted(SMALL))
def test_example_runs(name, tmp_path):
    if not (EXAMPLES / f"{name}.py").exists():
        pytest.skip(f"examples/{name}.py is not in this tree")
    args, outputs = SMALL[name]
    out = tmp_path / "out"
    cmd = [sys.executable, str(EXAMPLES / f"{name}.py"), *args] + (["--out", str(out)] if args else [])
    env = dict(os.environ, MPLBACKEND="Agg")
    r = subprocess.run(cmd, cwd=tmp_path, env=env, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, f"{name} failed:\n{r.stdout[-3000:]}\n{r.stderr[-3000:]}"
    for f in outputs:
        assert (out / f).is_file(), f"{name} did not write {f}"
    if name == "quickstart":
        assert (tmp_path / "quickstart.png").is_file()
        # the inverse design reached its target: the static tip 20 mm above the clamp
        z = float(re.search(r"static tip z = ([-\d.]+) m", r.stdout).group(1))
        assert abs(z - 0.02) < 2e-4, r.stdout
