"""Look presets: a versioned JSON format, import/export, and the bundled starting looks.

A preset holds the artist settings of ``HairLookSettings`` (not the environment).  Applying one is
all or nothing: a malformed file, an unknown key, a wrong type, an out-of-range value or a newer
schema version is rejected with a message naming it, and the settings stay as they were.

The preset menu lists the bundled looks and the artist's own, saved as the same JSON into a user
folder (Blender's per-extension user folder).  Blender's own preset system stores presets as Python
scripts it executes; JSON keeps a shared or downloaded preset data, checked before anything changes.
"""
from __future__ import annotations

import json
import os
import re

from ..precompute.cache import write_bytes_atomic

SCHEMA = "hair_lookdev.preset"
VERSION = 1
MAX_BYTES = 1 << 20
LIBRARY = os.path.join(os.path.dirname(os.path.abspath(__file__)), "presets")
KEYS = ("shift_R", "shift_TT", "shift_TRT", "width_R", "width_TT", "width_TRT", "absorption", "ior",
        "eccentricity", "glint", "caustic_width", "lobe_R", "lobe_TT", "lobe_TRT",
        "gain_R", "gain_TT", "gain_TRT", "density_front", "density_back", "gain_MS")


class PresetError(ValueError):
    """A preset cannot be applied; nothing was changed."""


def to_dict(look, name="") -> dict:
    settings = {}
    for key in KEYS:
        value = getattr(look, key)
        settings[key] = [float(v) for v in value] if key == "absorption" else value
    return {"schema": SCHEMA, "version": VERSION, "name": name, "settings": settings}


def _checked(look, data) -> dict:
    """The validated settings of a preset dict, or PresetError."""
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        raise PresetError(f"not a hair look preset (expected \"schema\": \"{SCHEMA}\")")
    version = data.get("version")
    if not isinstance(version, int) or version < 1:
        raise PresetError(f"preset version {version!r} is not a positive integer")
    if version > VERSION:
        raise PresetError(f"preset version {version} is newer than this add-on reads ({VERSION}): update the add-on")
    settings = data.get("settings")
    if not isinstance(settings, dict):
        raise PresetError("preset has no \"settings\" object")
    unknown = sorted(set(settings) - set(KEYS))
    if unknown:
        raise PresetError(f"unknown preset keys {unknown}; known keys: {', '.join(KEYS)}")
    props = type(look).bl_rna.properties
    out = {}
    for key, value in settings.items():
        prop = props[key]
        if prop.type == 'BOOLEAN':
            ok = isinstance(value, bool)
        elif key == "absorption":
            ok = (isinstance(value, list) and len(value) == 3
                  and all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value))
        else:
            ok = isinstance(value, (int, float)) and not isinstance(value, bool)
        if not ok:
            raise PresetError(f"preset value {key}={value!r} has the wrong type")
        if prop.type == 'FLOAT':
            values = value if isinstance(value, list) else [value]
            if any(not (prop.hard_min <= float(v) <= prop.hard_max) for v in values):
                raise PresetError(f"preset value {key}={value!r} is outside {prop.hard_min:g} .. {prop.hard_max:g}")
        out[key] = value
    return out


def apply(look, data) -> None:
    """Apply a preset dict to the settings, all or nothing."""
    for key, value in _checked(look, data).items():
        setattr(look, key, value)


def load(path) -> dict:
    try:
        if os.path.getsize(path) > MAX_BYTES:
            raise PresetError(f"{path} is larger than {MAX_BYTES >> 10} KiB: not a preset")
        with open(path, encoding="utf-8") as f:
            return json.load(f)
    except (OSError, UnicodeDecodeError) as e:
        raise PresetError(f"cannot read preset {path}: {e}") from e
    except json.JSONDecodeError as e:
        raise PresetError(f"{path} is not valid JSON (line {e.lineno}): {e.msg}") from e


def save(look, path, name="") -> None:
    write_bytes_atomic(path, (json.dumps(to_dict(look, name), indent=2) + "\n").encode())


def library() -> dict:
    """Bundled presets: name -> path."""
    return {os.path.splitext(f)[0]: os.path.join(LIBRARY, f) for f in sorted(os.listdir(LIBRARY))
            if f.endswith(".json")}


def user_presets(folder) -> dict:
    """The artist's saved presets in ``folder``: name -> path."""
    if not folder or not os.path.isdir(folder):
        return {}
    return {os.path.splitext(f)[0]: os.path.join(folder, f) for f in sorted(os.listdir(folder))
            if f.endswith(".json") and not f.startswith(".")}


def file_name(name) -> str:
    """A preset name as a safe file stem (letters, digits, '-', '_'; spaces become '_')."""
    stem = re.sub(r"[^A-Za-z0-9_-]+", "_", name.strip()).strip("_")
    if not stem:
        raise PresetError(f"preset name {name!r} has no letters or digits: type a name")
    return stem


def find(name, folder) -> str:
    """The path of the preset called ``name``: the artist's own first, then the bundled ones."""
    path = user_presets(folder).get(name) or library().get(name)
    if path is None:
        known = ", ".join(sorted({**library(), **user_presets(folder)}))
        raise PresetError(f"no preset named {name!r}; known: {known}")
    return path


def add(look, name, folder) -> str:
    """Save the settings as the artist's preset ``name`` (replacing one of that name); returns its path."""
    os.makedirs(folder, exist_ok=True)
    path = os.path.join(folder, file_name(name) + ".json")
    save(look, path, name.strip())
    return path


def remove(name, folder) -> None:
    """Delete the artist's preset ``name``; the bundled looks cannot be removed."""
    saved = user_presets(folder)
    path = saved.get(name) or saved.get(file_name(name))
    if path is None:
        raise PresetError(f"{name!r} is bundled with the add-on and cannot be removed" if name in library()
                          else f"no saved preset named {name!r}")
    os.remove(path)
