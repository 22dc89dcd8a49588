"""Shared bench plumbing: load the repository as the package ``hair_lookdev``; write tables atomically."""
import os
import runpy

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
RESULTS = os.path.join(ROOT, "bench", "results")


def load_package(name="hair_lookdev"):
    """The repository root as package ``name``, through the loader in the root ``__main__.py``."""
    return runpy.run_path(os.path.join(ROOT, "__main__.py"))["load_package"](name)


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
