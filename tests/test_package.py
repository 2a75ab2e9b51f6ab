"""The package imports lazily: every public name resolves on first use, and the command line's
module (``jaxbeam --help``, argument errors) loads without JAX."""

import subprocess
import sys
import types

import jaxbeam


def _fresh(code):
    """Run ``code`` in a fresh interpreter (no test-session imports) and return its stdout."""
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert out.returncode == 0, out.stderr
    return out.stdout


def test_every_public_name_resolves():
    assert len(jaxbeam.__all__) == len(set(jaxbeam.__all__))
    for name in jaxbeam.__all__:
        obj = getattr(jaxbeam, name)
        assert obj is not None, name
        if name != "__version__" and not isinstance(obj, types.ModuleType):
            # the object is the one its submodule defines (or re-exports)
            assert getattr(sys.modules[f"jaxbeam.{jaxbeam._EXPORTS[name]}"], name) is obj, name
    assert set(jaxbeam.__all__) <= set(dir(jaxbeam))
    ns = {}
    exec("from jaxbeam import *", ns)
    assert set(jaxbeam.__all__) <= set(ns)


def test_submodule_named_like_a_function_keeps_the_function():
    # importing jaxbeam.simulate (the module) must not replace jaxbeam.simulate (the function)
    out = _fresh("import jaxbeam.simulate, jaxbeam, types; from jaxbeam import simulate; "
                 "print(isinstance(jaxbeam.simulate, types.ModuleType), simulate is jaxbeam.simulate, "
                 "callable(simulate), type(jaxbeam.geometry.lie).__name__)")
    assert out.split() == ["False", "True", "True", "module"]


def test_submodules_reachable_as_attributes_and_unknown_names_raise():
    assert isinstance(jaxbeam.io.scenefile, types.ModuleType) and jaxbeam.io.scenefile.load_scene is jaxbeam.load_scene
    assert isinstance(jaxbeam.geometry.lie, types.ModuleType) and isinstance(jaxbeam.runtime.xla_options, types.ModuleType)
    try:
        jaxbeam.no_such_name
    except AttributeError as e:
        assert "no_such_name" in str(e)
    else:
        raise AssertionError("jaxbeam.no_such_name resolved")


def test_cli_module_imports_without_jax():
    out = _fresh("import sys, jaxbeam, jaxbeam.cli; print('jax' in sys.modules, 'numpy' in sys.modules)")
    assert out.split() == ["False", "False"]


def test_help_argument_errors_and_missing_files_do_not_import_jax():
    code = ("import sys, jaxbeam.cli\n"
            "for argv in (['--help'], ['run'], ['nosuchcommand'], ['run', 'x.toml', '-o', 'y.h5', '--chunk-saves', 'many']):\n"
            "    try:\n"
            "        jaxbeam.cli.main(argv)\n"
            "    except SystemExit as e:\n"
            "        print(argv[0], e.code, file=sys.stderr)\n"
            "print('missing', jaxbeam.cli.main(['info', 'no-such-scene.toml']), file=sys.stderr)\n"
            "print('jax' in sys.modules)\n")
    proc = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert proc.stdout.strip().splitlines()[-1] == "False", proc.stderr
    assert "--help 0" in proc.stderr and "nosuchcommand 2" in proc.stderr and "Traceback" not in proc.stderr
    assert "no such scene file" in proc.stderr and "missing 2" in proc.stderr  # a wrong path answers before JAX loads
    assert "usage: jaxbeam" in proc.stdout


def test_first_import_of_each_submodule_works():
    # with a lazy package a submodule may be the first one loaded: no import cycle may depend on
    # the order the package used to import them in
    out = _fresh("import jaxbeam.simulate, jaxbeam.statics, jaxbeam.io.results, jaxbeam.io.plot; print('ok')")
    assert out.strip() == "ok"
    out = _fresh("import jaxbeam.integrators.diffrax_route; print('ok')")
    assert out.strip() == "ok"
