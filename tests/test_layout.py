"""The package layout, enforced on the source: every module under mechhw/ is parsed with
``ast`` (nothing is imported or run).

Enforced rules (each test below is one rule):

1. ``mechhw.design`` imports nothing from mechhw.files, jobs, render, drivers, calib, ui or
   fab, and no third-party package but numpy and scipy (and numba, the plan's optional
   JIT, which falls back to the same code uncompiled).
2. ``mechhw.drivers`` imports nothing from ``mechhw.design``.
3. No module is over 600 lines.
4. ``mechhw/cli.py`` is argparse only: besides the standard library it imports
   ``mechhw.errors`` and ``mechhw.jobs.*`` and nothing else of mechhw.
5. matplotlib is imported only under ``mechhw/render/``.
6. Format libraries (tomllib, tomli_w, svgelements, ezdxf) are imported only under
   ``mechhw/files/``.
7. Only ``mechhw/jobs/``, ``mechhw/files/`` and ``mechhw/render/`` touch the file system:
   elsewhere no ``open()``, no ``Path.read_*/write_*``, ``mkdir``, ``unlink``, ``rmdir``,
   no ``os.replace/remove/rename/makedirs``, no ``shutil`` copies or removals, no
   ``tempfile``, no ``np.load/save/savez/loadtxt/savetxt``. Reading the package's own data
   through ``importlib.resources`` (``resources.files(...)``) is allowed, and so is the
   device I/O listed in ``DEVICE_IO`` (sysfs, serial ports and ptys are devices, not
   user files).

Not enforced here (reviewed by hand): that jobs/ are "files in -> files out", docstrings.
"""

from __future__ import annotations

import ast
import sys
from pathlib import Path

PKG = Path(__file__).resolve().parents[1] / "mechhw"
MODULES = sorted(p for p in PKG.rglob("*.py") if "__pycache__" not in p.parts)
STDLIB = set(sys.stdlib_module_names)


def name_of(path: Path) -> str:
    rel = path.relative_to(PKG.parent).with_suffix("")
    parts = rel.parts[:-1] if rel.name == "__init__" else rel.parts
    return ".".join(parts)


def is_module(mod: str) -> bool:
    """Whether ``mod`` (e.g. ``mechhw.files.target``) is a module or package of the checkout."""
    if not mod.startswith("mechhw."):
        return False
    p = PKG.joinpath(*mod.split(".")[1:])
    return p.with_suffix(".py").exists() or (p / "__init__.py").exists()


def imports(path: Path) -> list[tuple[int, str]]:
    """(line, absolute module name) of every import in the module, relative ones resolved."""
    tree = ast.parse(path.read_text(encoding="utf-8"))
    me = name_of(path)
    package = me if path.name == "__init__.py" else me.rpartition(".")[0]
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Import):
            out += [(node.lineno, a.name) for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = package.split(".")[: len(package.split(".")) - node.level + 1]
                mod = ".".join(base + ([node.module] if node.module else []))
            else:
                mod = node.module or ""
            out.append((node.lineno, mod))
            out += [(node.lineno, f"{mod}.{a.name}") for a in node.names if is_module(f"{mod}.{a.name}")]
    return out


def under(path: Path, *dirs: str) -> bool:
    rel = path.relative_to(PKG)
    return any(rel.parts[0] == d for d in dirs) or (len(rel.parts) == 1 and rel.name in dirs)


def within(mod: str, *pkgs: str) -> bool:
    return any(mod == p or mod.startswith(p + ".") for p in pkgs)


def report(bad: list[str]) -> str:
    return "\n" + "\n".join(sorted(set(bad)))


def rel(path: Path) -> str:
    return str(path.relative_to(PKG.parent))


def test_there_are_modules_to_check():
    assert len(MODULES) > 30 and (PKG / "cli.py") in MODULES


def test_rule1_design_is_numpy_scipy_only():
    banned = [f"mechhw.{p}" for p in ("files", "jobs", "render", "drivers", "calib", "ui", "fab")]
    bad = []
    for p in MODULES:
        if not under(p, "design"):
            continue
        for line, mod in imports(p):
            top = mod.split(".")[0]
            if within(mod, *banned):
                bad.append(f"{rel(p)}:{line} imports {mod}")
            elif top not in STDLIB and top not in ("numpy", "scipy", "numba", "mechhw"):
                bad.append(f"{rel(p)}:{line} imports third-party {mod}")
            elif top == "mechhw" and not within(mod, "mechhw.design", "mechhw.errors"):
                bad.append(f"{rel(p)}:{line} imports {mod}")
    assert not bad, report(bad)


def test_rule2_drivers_import_nothing_from_design():
    bad = [f"{rel(p)}:{line} imports {mod}" for p in MODULES if under(p, "drivers")
           for line, mod in imports(p) if within(mod, "mechhw.design")]
    assert not bad, report(bad)


def test_rule3_no_module_over_600_lines():
    bad = [f"{rel(p)}: {n} lines" for p in MODULES
           if (n := len(p.read_text(encoding="utf-8").splitlines())) > 600]
    assert not bad, report(bad)


def test_rule4_cli_is_argparse_only():
    bad = [f"mechhw/cli.py:{line} imports {mod}" for line, mod in imports(PKG / "cli.py")
           if mod.split(".")[0] not in STDLIB and not within(mod, "mechhw.errors", "mechhw.jobs")]
    assert not bad, report(bad)


def test_rule5_matplotlib_only_in_render():
    bad = [f"{rel(p)}:{line} imports {mod}" for p in MODULES if not under(p, "render")
           for line, mod in imports(p) if within(mod, "matplotlib")]
    assert not bad, report(bad)


def test_rule6_format_libraries_only_in_files():
    bad = [f"{rel(p)}:{line} imports {mod}" for p in MODULES if not under(p, "files")
           for line, mod in imports(p) if within(mod, "tomllib", "tomli_w", "svgelements", "ezdxf")]
    assert not bad, report(bad)


FS_METHODS = {"read_text", "read_bytes", "write_text", "write_bytes", "mkdir", "unlink", "rmdir",
              "savez", "savez_compressed", "savetxt", "loadtxt", "makedirs"}
FS_MODULE_CALLS = {("os", "replace"), ("os", "remove"), ("os", "unlink"), ("os", "makedirs"), ("os", "rename"),
                   ("np", "load"), ("np", "save"), ("numpy", "load"), ("numpy", "save"),
                   ("shutil", "copy"), ("shutil", "copy2"), ("shutil", "copyfile"), ("shutil", "copytree"),
                   ("shutil", "move"), ("shutil", "rmtree")}
# modules allowed one kind of access, with the reason
DEVICE_IO = {"mechhw/drivers/dynamixel/port.py": "reads the USB-serial latency timer from sysfs"}


def _chain(node) -> str:
    """Dotted text of a call's function expression, e.g. ``resources.files().read_text``."""
    if isinstance(node, ast.Attribute):
        return _chain(node.value) + "." + node.attr
    if isinstance(node, ast.Call):
        return _chain(node.func) + "()"
    if isinstance(node, ast.Name):
        return node.id
    if isinstance(node, ast.BinOp):
        return _chain(node.left) + "/" + _chain(node.right)
    return "?"


def fs_calls(path: Path) -> list[str]:
    tree = ast.parse(path.read_text(encoding="utf-8"))
    out = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Call):
            f = node.func
            text = _chain(f)
            if "resources.files()" in text:
                continue  # the package's own data
            if isinstance(f, ast.Name) and f.id == "open":
                out.append(f"{node.lineno}: open()")
            elif isinstance(f, ast.Attribute) and f.attr in FS_METHODS:
                out.append(f"{node.lineno}: {text}()")
            elif isinstance(f, ast.Attribute) and isinstance(f.value, ast.Name) and (f.value.id, f.attr) in FS_MODULE_CALLS:
                out.append(f"{node.lineno}: {text}()")
        elif isinstance(node, (ast.Import, ast.ImportFrom)):
            names = [a.name for a in node.names] if isinstance(node, ast.Import) else [node.module or ""]
            out += [f"{node.lineno}: imports {n}" for n in names if n.split(".")[0] == "tempfile"]
    return out


def test_rule7_only_jobs_files_render_touch_the_file_system():
    bad = [f"{rel(p)}:{c}" for p in MODULES if not under(p, "jobs", "files", "render") and rel(p) not in DEVICE_IO
           for c in fs_calls(p)]
    assert not bad, report(bad)


def test_the_rules_catch_what_they_should(tmp_path):
    """The checkers themselves, on a module written to break every rule."""
    fake = tmp_path / "mechhw" / "design" / "bad.py"
    fake.parent.mkdir(parents=True)
    fake.write_text("import matplotlib.pyplot as plt\nfrom mechhw.files import target\nfrom ..jobs import demo\n"
                    "import numpy as np\nopen('x')\nnp.savez('y')\nfrom pathlib import Path\nPath('z').write_text('')\n"
                    "from importlib import resources\nresources.files('mechhw').joinpath('d').read_text()\n"
                    "import shutil\nshutil.which('gcc')\nshutil.rmtree('w')\nimport tempfile\n")
    global PKG
    old, PKG = PKG, tmp_path / "mechhw"
    try:
        mods = [m for _, m in imports(fake)]
        assert "mechhw.files" in mods and "mechhw.jobs" in mods
        calls = fs_calls(fake)
        assert sorted(int(c.split(":")[0]) for c in calls) == [5, 6, 8, 13, 14]
    finally:
        PKG = old
