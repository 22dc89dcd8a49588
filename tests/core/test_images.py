"""Image and cache files: modes under the umask (read by os.stat), the OpenEXR wheel imported only where
an EXR is read or written, and the error when it is missing."""
import ast
import os
import stat
import sys

import numpy as np
import pytest

from hair_lookdev.precompute import cache, images

ROOT = os.path.dirname(os.path.dirname(os.path.dirname(os.path.abspath(__file__))))


@pytest.fixture(params=[0o022, 0o002], ids=["umask022", "umask002"])
def umask(request):
    previous = os.umask(request.param)
    yield request.param
    os.umask(previous)


def mode(path):
    return oct(stat.S_IMODE(os.stat(path).st_mode))


@pytest.mark.parametrize("existing", [None, 0o600, 0o644])
def test_atomic_writes_honour_the_umask(tmp_path, umask, existing):
    """A new file, or one written over a 0600 or 0644 file, gets 0666 less the umask, as open() gives a
    new file (mkstemp's 0600 made frames, presets and caches unreadable on a shared farm)."""
    for name, write in (("bytes.json", lambda p: cache.write_bytes_atomic(p, b"{}")),
                        ("frame.exr", lambda p: images.write_exr(p, {"": np.zeros((2, 3, 4), np.float32)}))):
        path = str(tmp_path / name)
        if existing is not None:
            with open(path, "wb"):
                pass
            os.chmod(path, existing)
        write(path)
        assert mode(path) == oct(0o666 & ~umask), name
    assert sorted(os.listdir(tmp_path)) == ["bytes.json", "frame.exr"]


def _imports_run_on_import(tree):
    """Modules named by the import statements that run when the module is imported (not inside a function)."""
    pending = list(tree.body)
    while pending:
        node = pending.pop()
        if isinstance(node, (ast.FunctionDef, ast.AsyncFunctionDef, ast.Lambda)):
            continue
        if isinstance(node, ast.Import):
            yield from (a.name for a in node.names)
        elif isinstance(node, ast.ImportFrom) and node.level == 0:
            yield node.module
        pending.extend(ast.iter_child_nodes(node))


@pytest.mark.parametrize("folder", ["addon", "precompute"])
def test_openexr_is_imported_only_where_an_exr_is_read_or_written(folder):
    for base, _, files in os.walk(os.path.join(ROOT, folder)):
        for f in (f for f in files if f.endswith(".py")):
            path = os.path.join(base, f)
            tree = ast.parse(open(path, encoding="utf-8").read(), path)
            eager = [m for m in _imports_run_on_import(tree) if m.split(".")[0] in ("OpenEXR", "Imath")]
            assert not eager, f"{os.path.relpath(path, ROOT)} imports {eager} when imported: import it in the function"


def test_a_missing_wheel_names_itself_and_the_fix(tmp_path, monkeypatch):
    monkeypatch.setitem(sys.modules, "OpenEXR", None)             # `import OpenEXR` raises ImportError
    for act in (lambda: images.write_exr(str(tmp_path / "x.exr"), {"": np.zeros((2, 2, 4))}),
                lambda: images.read_exr(str(tmp_path / "x.exr"))):
        with pytest.raises(images.OpenEXRMissing, match=r"OpenEXR Python wheel \(OpenEXR==3\.5\.3\).*reinstall "
                                                         r"the extension.*pip install OpenEXR==3\.5\.3"):
            act()
    assert not os.listdir(tmp_path)
