"""``python <repo> COMMAND ...``: the project's own entry point (demo, render) outside Blender's UI.

Loads the repository root as the package ``hair_lookdev``, as Blender loads the extension, then hands
the arguments to ``addon.cli``.  Tests and benchmarks reuse ``load_package``.
"""
import importlib.util
import os
import sys

ROOT = os.path.dirname(os.path.abspath(__file__))


def load_package(name="hair_lookdev"):
    """Import the repository root as package ``name`` (relative imports work as in Blender)."""
    if name in sys.modules:
        return sys.modules[name]
    spec = importlib.util.spec_from_file_location(
        name, os.path.join(ROOT, "__init__.py"), submodule_search_locations=[ROOT])
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


if __name__ == "__main__":
    load_package()
    from hair_lookdev.addon import cli
    sys.exit(cli.main(sys.argv[1:]))
