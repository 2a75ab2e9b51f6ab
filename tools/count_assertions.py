"""Count the checks in the test suite: ``assert`` statements, ``np.testing``/``numpy.testing``
assertions and ``pytest.raises``/``pytest.warns`` (or ``pytest.approx`` comparisons inside
asserts, counted once as asserts), per file and in total, by parsing the files (no import).

    python tools/count_assertions.py [tests] [--per-file]
    python tools/count_assertions.py --rev HEAD~3     # the tests of a git revision
"""

import argparse
import ast
import subprocess
import sys
from pathlib import Path


def count(source):
    """``(asserts, np_testing, raises)`` of one file's source."""
    tree = ast.parse(source)
    asserts = np_testing = raises = 0
    for node in ast.walk(tree):
        if isinstance(node, ast.Assert):
            asserts += 1
        elif isinstance(node, ast.Call):
            f = ast.unparse(node.func)
            if ".testing.assert" in f or f.startswith("assert_allclose") or f.startswith("assert_array"):
                np_testing += 1
            elif f in ("pytest.raises", "pytest.warns", "raises", "warns"):
                raises += 1
    return asserts, np_testing, raises


def sources(root, rev):
    if rev is None:
        return {str(p): p.read_text() for p in sorted(Path(root).rglob("test_*.py"))}
    names = subprocess.run(["git", "ls-tree", "-r", "--name-only", rev, root], capture_output=True, text=True,
                           check=True).stdout.split()
    return {n: subprocess.run(["git", "show", f"{rev}:{n}"], capture_output=True, text=True, check=True).stdout
            for n in names if Path(n).name.startswith("test_") and n.endswith(".py")}


def main(argv=None):
    ap = argparse.ArgumentParser()
    ap.add_argument("root", nargs="?", default="tests")
    ap.add_argument("--rev", default=None, help="count the files of this git revision instead of the working tree")
    ap.add_argument("--per-file", action="store_true")
    a = ap.parse_args(argv)
    tot = [0, 0, 0]
    for name, src in sources(a.root, a.rev).items():
        c = count(src)
        tot = [x + y for x, y in zip(tot, c)]
        if a.per_file:
            print(f"{name:50s} assert {c[0]:4d}  np.testing {c[1]:4d}  raises/warns {c[2]:4d}")
    print(f"total: {sum(tot)} checks (assert {tot[0]}, np.testing {tot[1]}, pytest.raises/warns {tot[2]})")


if __name__ == "__main__":
    sys.exit(main())
