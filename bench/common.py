"""Shared bench plumbing: load the repository as the package ``hair_lookdev``; write tables atomically."""
import importlib.util
import os
import sys

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "bench", "results")


def load_package(name="hair_lookdev"):
    if name not in sys.modules:
        spec = importlib.util.spec_from_file_location(
            name, os.path.join(ROOT, "__init__.py"), submodule_search_locations=[ROOT])
        module = importlib.util.module_from_spec(spec)
        sys.modules[name] = module
        spec.loader.exec_module(module)
    return sys.modules[name]


def markdown_table(header, rows):
    lines = ["| " + " | ".join(header) + " |", "|" + "---|" * len(header)]
    lines += ["| " + " | ".join(str(c) for c in row) + " |" for row in rows]
    return "\n".join(lines) + "\n"


def save_text(name, text):
    load_package()
    from hair_lookdev.precompute.cache import write_bytes_atomic
    os.makedirs(RESULTS, exist_ok=True)
    write_bytes_atomic(os.path.join(RESULTS, name), text.encode())
    print(text)
