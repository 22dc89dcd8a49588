"""``python <repo> COMMAND ...``: the project's own entry point (demo, render) outside Blender's UI.

Loads the repository root as the package ``hair_lookdev``, as Blender loads the extension, then hands
the arguments to ``addon.cli``.
"""
import importlib.util
import os
import sys

ROOT = os.path.dirname(os.path.abspath(__file__))


def _load_package(name="hair_lookdev"):
    spec = importlib.util.spec_from_file_location(
        name, os.path.join(ROOT, "__init__.py"), submodule_search_locations=[ROOT])
    module = importlib.util.module_from_spec(spec)
    sys.modules[name] = module
    spec.loader.exec_module(module)
    return module


if __name__ == "__main__":
    _load_package()
    from hair_lookdev.addon import cli
    sys.exit(cli.main(sys.argv[1:]))
