"""Pages generated when the site is built (run by the mkdocs-gen-files plugin).

* ``reference/``: one page per public module of the package (every ``jaxbeam/**/*.py`` whose path
  has no component starting with ``_``), rendered from its docstrings by mkdocstrings, and an index
  listing every name of ``jaxbeam.__all__`` with a link to its documentation. A module or a name
  added later appears without editing anything here; a name of ``__all__`` whose documentation
  cannot be found fails ``mkdocs build --strict`` (an unresolved cross-reference).
* ``benchmarks.md``: every ``benchmarks/results/*.json`` as tables and its figures, with a short
  description per script. The page is generated, not committed, so that no measured number is
  ever copied by hand and the page cannot disagree with the records it shows.

Run standalone (``python docs/gen_pages.py OUTDIR``) to write the same pages to a folder.
"""

from __future__ import annotations

import importlib
import inspect
import json
import math
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = "jaxbeam"
RESULTS = ROOT / "benchmarks" / "results"


# ----------------------------------------------------------------------------------------------
# API reference
# ----------------------------------------------------------------------------------------------


def public_modules():
    """Dotted names of the package's public modules and packages, sorted."""
    out = []
    for path in sorted((ROOT / PKG).rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        if any(p.startswith("_") for p in parts):
            continue
        out.append(".".join(parts))
    return out


def _is_package(mod):
    return (ROOT / Path(*mod.split(".")) / "__init__.py").exists()


def module_page(mod):
    """Markdown of one module's page: its docstring and public members, or a package's submodules."""
    if _is_package(mod):
        subs = [m for m in public_modules() if m.rsplit(".", 1)[0] == mod and m != mod]
        here = mod.rsplit(".", 1)[-1]
        lines = [f"# `{mod}`", "", f"::: {mod}", "    options:", "      members: false", "      show_root_heading: false", ""]
        if subs:
            lines += ["Modules:", ""] + [f"- [`{m}`]({here}/{m.rsplit('.', 1)[-1]}.md)" for m in subs] + [""]
        return "\n".join(lines)
    return f"# `{mod}`\n\n::: {mod}\n    options:\n      show_root_heading: false\n"


def _defining_module(obj):
    if inspect.ismodule(obj):
        return obj.__name__
    return getattr(obj, "__module__", None)


def reference_index(modules):
    """The index: every name of ``jaxbeam.__all__``, grouped by the module that defines it."""
    sys.path.insert(0, str(ROOT))
    pkg = importlib.import_module(PKG)
    names = list(getattr(pkg, "__all__", None) or [n for n in dir(pkg) if not n.startswith("_")])
    groups, loose = {}, []
    for name in names:
        if name.startswith("__"):  # __version__ and the like: said in prose below
            continue
        obj = getattr(pkg, name)
        mod = _defining_module(obj)
        if inspect.ismodule(obj) and mod in modules:
            groups.setdefault(mod, []).append((name, f"[`{name}`][{mod}] (module)"))
        elif mod in modules and (inspect.isclass(obj) or callable(obj)):
            groups.setdefault(mod, []).append((name, f"[`{name}`][{mod}.{name}]"))
        else:  # defined in a private module, or not a class/function: documented here
            loose.append(name)
    lines = [
        "# API reference",
        "",
        f"Every public name of `{PKG}` (its `__all__`, {len(names)} names), by the module that defines",
        f"it. `import {PKG} as jb` imports nothing else until a name is used; `jb.Rod` is",
        f"`{PKG}.rod.Rod`. The module pages (left) also document names that are not re-exported at",
        "the top level. These pages are generated from the docstrings when the site is built.",
        "",
    ]
    for mod in sorted(groups):
        items = sorted(groups[mod], key=lambda t: (t[0].lower(), t[0]))
        lines += [f"## [`{mod}`]({mod.replace('.', '/')}.md)", "", ", ".join(i for _, i in items), ""]
    if loose:
        lines += ["## Other names", ""]
        for name in loose:
            obj = getattr(pkg, name)
            mod = _defining_module(obj)
            if mod and (inspect.isclass(obj) or callable(obj)):
                lines += [f"::: {mod}.{name}", ""]
            else:
                lines += [f"- `{name}` = `{obj!r}`", ""]
    if "__version__" in names:
        lines += [f"`{PKG}.__version__` is the installed version (`{pkg.__version__}`).", ""]
    return "\n".join(lines)


def reference_pages():
    """``{path: text}`` of the API reference, with the literate-nav ``SUMMARY.md``."""
    modules = public_modules()
    pages = {"reference/index.md": reference_index(set(modules))}
    nav = ["* [Index](index.md)"]
    for mod in modules:
        if mod == PKG:  # the package itself: the index above lists its names
            continue
        rel = Path(*mod.split(".")).with_suffix(".md")
        pages[f"reference/{rel.as_posix()}"] = module_page(mod)
        nav.append("    " * (mod.count(".") - 1) + f"* [{mod.split('.', 1)[1]}]({rel.as_posix()})")
    pages["reference/SUMMARY.md"] = "\n".join(nav) + "\n"
    return pages


# ----------------------------------------------------------------------------------------------
# Benchmarks page
# ----------------------------------------------------------------------------------------------

#: What each results file holds and how to rerun it (prose only: every number on the page comes
#: from the JSON records). A results file not named here still appears, with its own fields.
BENCHMARKS = {
    "explicit_core": (
        "Explicit integrator: convergence and speed",
        "python benchmarks/explicit_core.py [--quick] [--json PATH]",
        "Case P1: convergence of the explicit Lie-group integrator in the mesh size and the step, the "
        "largest stable step at N = 50 found by bisection against the power-iteration estimate and "
        "the closed-form bound, and element-steps per second (compilation timed separately).",
    ),
    "work_precision": (
        "Work against precision: every integrator, and PyElastica",
        "python benchmarks/work_precision.py [--quick] [--json PATH] [--cases P1,P2,G1] [--no-pyelastica]",
        "Tip error against wall time for every integrator on P1, P2 and the stiff guidewire G1, with "
        "the adaptive diffrax route and, after `pip install -e \".[bench]\"`, PyElastica run in the "
        "same process (model in `benchmarks/pyelastica_peer.py`: its own discretisation and "
        "PositionVerlet, shear stiffness set to the case's k·G·A, P2's magnetic torque as a "
        "material-frame forcing; its largest stable step is found by bisection). The `targets` "
        "records hold the speed ratios at 1e-3·ℓ and 1e-2·ℓ, the step ratio between generalized-α "
        "and PyElastica and PyElastica's gap to the reference. PyElastica converges at first order in "
        "the mesh, jaxbeam at second; on the stiff wire generalized-α takes steps that the explicit "
        "integrators cannot. Some of these records predate the closed-form forces (see "
        "*closed_form_forces*), so jaxbeam's speed ratios there are conservative.",
    ),
    "gradients_1thread": (
        "Gradients through rollouts, one core",
        "python benchmarks/gradients.py --threads 1 --json benchmarks/results/gradients_1thread.json",
        "Time of loss-and-gradient over the time of the forward rollout (`ratio`), and XLA's compiled "
        "peak temporary memory, against the number of steps, in each `checkpoint=` mode (`True`: "
        "√-blocks; `\"steps\"`: every step's input; `False`: every step's linearisation), for the "
        "explicit integrator and generalized-α on the damped case P3. The forward and the gradient "
        "are timed interleaved (best of several rounds), so that drift of a shared machine moves "
        "both alike. Choose `\"steps\"` where T × the state fits in memory (fastest gradient), "
        "`True` for long rollouts (memory ∝ √T, one extra forward).",
    ),
    "gradients": (
        "Gradients through rollouts, all cores",
        "python benchmarks/gradients.py [--quick] [--n 10,40] [--integrators explicit_lgvi,generalized_alpha]",
        "As above with every core of the machine. XLA's CPU runtime runs a program's independent "
        "kernels concurrently; for kernels this small the hand-offs cost more than the overlap gains, "
        "so a single small rollout's gradient is faster confined to one core "
        "(`os.sched_setaffinity(0, {0})` before importing JAX); use the other cores for other designs "
        "(processes, or [batches over virtual devices](distributed.md)).",
    ),
    "closed_form_forces": (
        "Closed-form forces against automatic differentiation of the energy",
        "python benchmarks/closed_form_forces.py [--quick] [--json PATH] [--n 10,40,160]",
        "The elastic, Kelvin–Voigt and magnetic forces in closed form (with a closed-form tangent "
        "stiffness for their derivatives) against forces by automatic differentiation of the "
        "energy, side by side in one process on the gradient benchmark's P3 rollout: explicit "
        "forward, explicit loss-and-gradient and a generalized-α rollout (whose Newton Jacobian is "
        "the forces' linearisation). `max_diff` is the largest relative difference of the results.",
    ),
    "xla_options": (
        "Compiler options",
        "python benchmarks/xla_options.py [--quick] [--json PATH] [--threads K]",
        "The same programs compiled with a plain `jax.jit` (`default_s`), with only the option that "
        "keeps XLA:CPU's sum-reductions out of YNNPACK (`ynn_only_s`) and with `jb.jit` "
        "(`jaxbeam_s`, all of `jb.compiler_options()`), timed interleaved in one process, with "
        "compile times, the YNNPACK calls left in each program and the largest output difference. "
        "See [compiler options](guide/performance.md#compiler-options-cpu).",
    ),
    "scaling": (
        "Cost per step against N, and batch throughput",
        "python benchmarks/scaling.py [--quick] [--json PATH]",
        "Cost per step against the element count (25 … 1000) for every integrator, with fitted "
        "exponents (`fits`: every integrator is O(N)), and `vmap` throughput against the batch size.",
    ),
    "throughput": (
        "Throughput of batches over devices",
        "python benchmarks/throughput.py --devices 1,2 --timeout 420 --steps 50 --g1-steps 50",
        "P1 (N = 20, explicit) over batches 1 … 10⁴ in float32 and float64 on one and two (virtual) "
        "devices, each configuration in its own subprocess with a timeout (a hung configuration is "
        "named in `errors`); compiled memory per rollout and the float32–float64 tip difference. "
        "The published PyElastica-JAX figure is a GPU figure; the script reports the comparison when "
        "run on a GPU.",
    ),
    "statics": (
        "Statics",
        "python benchmarks/statics.py",
        "Equilibria by `solve_static` against known answers (elastica, arch limit load, damped "
        "dynamics run to rest), iterations, stability numbers, compile and run time.",
    ),
    "planar_speed": (
        "Planar reduced model against the 3D model",
        "python benchmarks/planar_speed.py [--part dynamics|statics]",
        "In-plane scenes with `PlanarLGVI` / `solve_static(model=\"planar\")` against the 3D model: "
        "speed-up and the difference of the results.",
    ),
    "kirchhoff": (
        "Kirchhoff rod against the full model",
        "python benchmarks/kirchhoff.py [--quick] [--json PATH]",
        "The inextensible, unshearable rod against the full model on the stiff guidewire G1 at equal "
        "steps: error, Newton iterations, wall time.",
    ),
    "hard_cases": (
        "Hard cases, float64 and float32",
        "python benchmarks/hard_cases.py [--quick]",
        "Two-turn roll-up (static and dynamic), a fast-spinning free rod, 10⁶ undamped steps, N = 1000, "
        "a stiff wire, a soft rod against the extensible heavy elastica, Euler buckling, "
        "snap-through and a too-coarse mesh, each in float64 and float32, against known answers. "
        "An outcome other than `ok` is the message the user would get.",
    ),
    "run_overhead": (
        "Chunked runs to a results file",
        "python benchmarks/run_overhead.py [--quick] [--long-seconds T] [--json PATH]",
        "Cost of `jaxbeam run` (chunked rollouts written to HDF5 with a progress bar) against one "
        "uncut rollout: one compiled rollout whose save count is traced, chunks sized to about a "
        "second of computing, and the host work outside the rollout.",
    ),
    "contact": (
        "Contact and friction",
        "python benchmarks/contact.py [--quick] [--json PATH] [--parts a,b,c,step] [--no-pyelastica]",
        "(a) `feed_bend`: work–precision of a guidewire fed into a 90° bend with friction, the explicit "
        "integrator and generalized-α against a fine-step generalized-α reference (`error`: tip path, "
        "`force_error`: feeder force; records `reference` hold its own Richardson estimate). (b) "
        "`incline_slide`, `incline_stick`, `floor_stop`: a rod on a plane with friction in jaxbeam and "
        "in PyElastica (`RodPlaneContactWithAnisotropicFriction`), same parameters and run, errors "
        "against the analytic answers. (c) `cost_*`: contact cost per step over the free-space step "
        "(`ratio`) by element count and by vessel-tree segment count (`primitives`). `feed_tube`: the "
        "largest generalized-α step on a fed rod against the explicit stable step. Details in the "
        "script's docstring.",
    ),
}

#: Fields not shown in the tables (long, nested or constant across records).
_SKIP = {"compiler_options", "tip", "trials", "detail", "walls_s", "overhead_pairs", "quick"}


def _fmt(v):
    if v is None:
        return "—"
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, int):
        return str(v)
    if isinstance(v, float):
        if not math.isfinite(v):
            return str(v)
        if v == 0:
            return "0"
        a = abs(v)
        if 1e-3 <= a < 1e5:
            return f"{v:.4g}"
        return f"{v:.3g}"
    s = str(v).replace("|", "\\|").replace("\n", " ")
    return s if len(s) <= 140 else s[:137] + "…"


def _scalar(v):
    return v is None or isinstance(v, (bool, int, float, str))


def records_of(data):
    """``(scalars of the top level, list of record dicts)`` of one results file."""
    if isinstance(data, list):
        return {}, [r for r in data if isinstance(r, dict)]
    if isinstance(data, dict):
        recs = data.get("records")
        top = {k: v for k, v in data.items() if k != "records"}
        return top, [r for r in recs if isinstance(r, dict)] if isinstance(recs, list) else []
    return {"value": data}, []


def table(records):
    cols = []
    for r in records:
        for k, v in r.items():
            if k not in cols and k not in _SKIP and _scalar(v):
                cols.append(k)
    cols = [c for c in cols if any(c in r for r in records)]
    if not cols:
        return ""
    out = ["| " + " | ".join(cols) + " |", "|" + "---|" * len(cols)]
    for r in records:
        out.append("| " + " | ".join(_fmt(r.get(c)) if _scalar(r.get(c)) else "…" for c in cols) + " |")
    return "\n".join(out)


def _top_lines(top):
    lines = []
    for k, v in top.items():
        if _scalar(v):
            lines.append(f"- `{k}`: {_fmt(v)}")
        elif isinstance(v, dict) and all(_scalar(x) for x in v.values()):
            lines.append(f"- `{k}`: " + ", ".join(f"{a} = {_fmt(b)}" for a, b in v.items()))
        elif isinstance(v, dict):  # e.g. scaling.json's fits: one line per entry
            lines.append(f"- `{k}`:")
            for a, b in v.items():
                if isinstance(b, dict):
                    b = ", ".join(f"{x} = {_fmt(y)}" for x, y in b.items() if _scalar(y))
                lines.append(f"    - {a}: {_fmt(b) if _scalar(b) else b}")
        elif isinstance(v, list) and not v:
            lines.append(f"- `{k}`: none")
    return lines


#: The compile times a user needs to choose (results file -> fields), shown first; the others follow
#: in a folded table. Values under half a second are cache hits of a program compiled before.
AT_A_GLANCE = {
    "scaling": ("compile_s",),
    "gradients_1thread": ("compile_forward_s", "compile_grad_s"),
    "statics": ("compile_s",),
    "xla_options": ("compile_jaxbeam_s",),
}


def compile_summary(files):
    """Markdown: range of the ``compile*`` fields per results file and program kind."""
    groups = {}
    for stem, path in files.items():
        try:
            _, recs = records_of(json.loads(path.read_text()))
        except ValueError:
            continue
        for r in recs:
            kind = " ".join(str(r[k]) for k in ("integrator", "method", "program") if isinstance(r.get(k), str))
            kind = kind or str(r.get("case", ""))
            for k, v in r.items():
                if k.startswith("compile") and isinstance(v, (int, float)) and not isinstance(v, bool) and v >= 0.5:
                    groups.setdefault((stem, kind, k), []).append(float(v))
    if not groups:
        return []
    head = ["| records | program | field | min (s) | max (s) | records |", "|---|---|---|---|---|---|"]

    def row(key):
        (stem, kind, k), vs = key, groups[key]
        return f"| [{stem}](#{_anchor(_title(stem))}) | {kind or '—'} | `{k}` | {_fmt(min(vs))} | {_fmt(max(vs))} | {len(vs)} |"

    first = [g for g in sorted(groups) if g[2] in AT_A_GLANCE.get(g[0], ())]
    rest = [g for g in sorted(groups) if g not in first]
    out = head + [row(g) for g in first] if first else []
    if rest:
        out += ["", f'??? note "every other compile time in the records ({len(rest)} programs)"', ""]
        out += ["    " + ln for ln in head + [row(g) for g in rest]]
    return out


def _script_doc(stem):
    """``(command, first paragraph of its docstring)`` of ``benchmarks/<stem>.py``, if it exists."""
    import ast

    script = ROOT / "benchmarks" / f"{stem}.py"
    if not script.exists():
        return None, None
    try:
        doc = ast.get_docstring(ast.parse(script.read_text(encoding="utf-8"))) or ""
    except SyntaxError:
        doc = ""
    para = " ".join(doc.strip().split("\n\n")[0].split())
    return f"python benchmarks/{stem}.py", para or None


def _title(stem):
    return BENCHMARKS[stem][0] if stem in BENCHMARKS else stem.replace("_", " ").capitalize()


def _anchor(title):
    """The anchor mkdocs' toc extension gives a heading (its default slugify)."""
    import re
    import unicodedata

    s = unicodedata.normalize("NFKD", title).encode("ascii", "ignore").decode()
    s = re.sub(r"[^\w\s-]", "", s).strip().lower()
    return re.sub(r"[-\s]+", "-", s)


def benchmarks_page(results=RESULTS, image_dir="img/benchmarks"):
    """``(markdown, {image name: source path})`` of the benchmarks page."""
    files = {p.stem: p for p in sorted(results.glob("*.json"))}
    order = [k for k in BENCHMARKS if k in files] + [k for k in files if k not in BENCHMARKS]
    images = {}
    md = [
        "# Benchmarks",
        "",
        "Every table on this page is generated from the records in `benchmarks/results/*.json` when",
        "the site is built (`docs/gen_pages.py`); rerun a script to replace its records. Speed is",
        "measured by these scripts, never asserted by a unit test; compile time and run time are",
        "recorded separately (`compile_*` and `*_s`, in seconds). The records were taken on a shared",
        "two-core CPU machine, whose speed drifts: compare numbers within one file (measured",
        "interleaved in one process where a file compares programs), not across files.",
        "",
        "How each choice these records support was made — alternatives tried and not kept, same-process",
        "A/B comparisons of earlier implementations — is told in the commit history of the files",
        "concerned (`git log -- jaxbeam/geometry/strain_map.py benchmarks/`), not here.",
        "",
        "## Compile times at a glance",
        "",
        "Ranges of the compile times in the records (seconds of tracing and XLA compilation on the",
        "first call of a program; later calls with the same scene structure reuse it), per results",
        "file and program: first those that tell which program costs what to compile, then all",
        "others. The ranges span element counts, step counts and checkpoint modes.",
        "",
        *compile_summary(files),
        "",
    ]
    for stem in order:
        path = files[stem]
        title, cmd, what = BENCHMARKS.get(stem, (_title(stem), None, None))
        if stem not in BENCHMARKS:
            cmd, what = _script_doc(stem)
        try:
            top, recs = records_of(json.loads(path.read_text()))
        except ValueError as e:
            md += [f"## {title}", "", f"`{path.name}` could not be read: {e}", ""]
            continue
        md += [f"## {title}", "", f"Records: `benchmarks/results/{path.name}`" + (f"; rerun with `{cmd}`." if cmd else "."), ""]
        if what:
            md += [what, ""]
        tl = _top_lines(top)
        if tl:
            md += tl + [""]
        png = results / f"{stem}.png"
        if png.exists():
            images[png.name] = png
            md += [f"![{title}]({image_dir}/{png.name})", ""]
        if recs:
            t = table(recs)
            if t:
                fold = "???" if len(recs) > 16 else "???+"
                md += [f'{fold} note "{len(recs)} records"', ""] + ["    " + ln for ln in t.splitlines()] + [""]
        sidecar = results / f"{stem}.md"
        if sidecar.exists():
            md += [f"A table written by the script itself: `benchmarks/results/{sidecar.name}`.", ""]
    return "\n".join(md), images


# ----------------------------------------------------------------------------------------------


def pages():
    """``{path: text or bytes}`` of every generated page and image."""
    out = dict(reference_pages())
    md, images = benchmarks_page()
    out["benchmarks.md"] = md
    for name, src in images.items():
        out[f"img/benchmarks/{name}"] = src.read_bytes()
    return out


def _write_with_gen_files():
    import mkdocs_gen_files

    for path, content in pages().items():
        mode = "wb" if isinstance(content, bytes) else "w"
        with mkdocs_gen_files.open(path, mode) as f:
            f.write(content)
        if path.startswith("reference/") and path.endswith(".md") and not path.endswith(("SUMMARY.md", "index.md")):
            mod = path[len("reference/"):-3].replace("/", ".")
            src = ROOT / Path(*mod.split("."))
            src = src / "__init__.py" if src.is_dir() else src.with_suffix(".py")
            mkdocs_gen_files.set_edit_path(path, src.relative_to(ROOT).as_posix())


if __name__ == "__main__":  # standalone: python docs/gen_pages.py OUTDIR
    dest = Path(sys.argv[1])
    for path, content in pages().items():
        p = dest / path
        p.parent.mkdir(parents=True, exist_ok=True)
        (p.write_bytes if isinstance(content, bytes) else p.write_text)(content)
    print(f"wrote {len(pages())} files under {dest}")
else:  # run by mkdocs-gen-files (runpy.run_path)
    _write_with_gen_files()
