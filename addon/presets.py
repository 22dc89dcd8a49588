"""Look presets: a versioned JSON format, import/export, and the bundled starting looks.

A preset holds the artist settings of ``HairLookSettings`` (not the environment).  Applying one is
all or nothing: a malformed file, an unknown key, a wrong type, an out-of-range value or a newer
schema version is rejected with a message naming it, and the settings stay as they were.

The preset menu lists the bundled looks and the artist's own, saved as the same JSON into a user
folder (Blender's per-extension user folder).  Blender's own preset system stores presets as Python
scripts it executes; JSON keeps a shared or downloaded preset data, checked before anything changes.

Version 2 stores the angles in radians, as the settings and Blender do; version 1 stored them in
degrees and is converted on load.  A preset's file is named after it: the name in any script, with only
the characters file systems refuse percent-encoded, so that two names never share a file.
"""
from __future__ import annotations

import json
import math
import os
import re
import unicodedata
import urllib.parse

from ..precompute.cache import write_bytes_atomic
from .properties import ANGLES

SCHEMA = "hair_lookdev.preset"
VERSION = 2
MAX_BYTES = 1 << 20
MAX_NAME = 60                   # characters: at most 240 UTF-8 bytes, under every file system's 255
MAX_DIGITS = 32                 # the longest number literal a preset may hold
_UNSAFE = re.compile(r'[%/\\:*?"<>|\x00-\x1f\x7f]|^[.\s]|[.\s]$')  # and '%', so that the encoding reverses
_RESERVED = {"CON", "PRN", "AUX", "NUL", *(f"{d}{i}" for d in ("COM", "LPT") for i in range(1, 10))}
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


def _header(data) -> dict:
    """The settings object of a preset dict of a version this add-on reads, or PresetError."""
    if not isinstance(data, dict) or data.get("schema") != SCHEMA:
        raise PresetError(f"not a hair look preset (expected \"schema\": \"{SCHEMA}\")")
    version = data.get("version")
    if not isinstance(version, int) or isinstance(version, bool) or version < 1:
        raise PresetError(f"preset version {version!r} is not a positive integer")
    if version > VERSION:
        raise PresetError(f"preset version {version} is newer than this add-on reads ({VERSION}): update the add-on")
    settings = data.get("settings")
    if not isinstance(settings, dict):
        raise PresetError("preset has no \"settings\" object")
    unknown = sorted(set(settings) - set(KEYS))
    if unknown:
        raise PresetError(f"unknown preset keys {unknown}; known keys: {', '.join(KEYS)}")
    return {key: (math.radians(value) if version == 1 and key in ANGLES and _is_number(value) else value)
            for key, value in settings.items()}


def _is_number(value):
    return isinstance(value, (int, float)) and not isinstance(value, bool)


def _inside(prop, value):
    """Within the property's limits, up to their float32 rounding (a version-1 60 degrees is the limit)."""
    return prop.hard_min - 1e-6 * abs(prop.hard_min) <= value <= prop.hard_max + 1e-6 * abs(prop.hard_max)


def _range(prop, key):
    lo, hi = prop.hard_min, prop.hard_max
    return f"{lo:.4g} .. {hi:.4g}" + (f" radians ({math.degrees(lo):g} .. {math.degrees(hi):g} degrees)"
                                      if key in ANGLES else "")


def _checked(look, data) -> dict:
    """The validated settings of a preset dict (angles in radians), or PresetError."""
    props = type(look).bl_rna.properties
    out = {}
    for key, value in _header(data).items():
        prop = props[key]
        if prop.type == 'BOOLEAN':
            ok = isinstance(value, bool)
        elif key == "absorption":
            ok = isinstance(value, list) and len(value) == 3 and all(_is_number(v) for v in value)
        else:
            ok = _is_number(value)
        if not ok:
            raise PresetError(f"preset value {key}={value!r} has the wrong type")
        if prop.type == 'FLOAT':
            values = value if isinstance(value, list) else [value]
            if not all(_inside(prop, float(v)) for v in values):
                raise PresetError(f"preset value {key}={value!r} is outside {_range(prop, key)}")
        out[key] = value
    return out


def apply(look, data) -> None:
    """Apply a preset dict to the settings, all or nothing."""
    for key, value in _checked(look, data).items():
        setattr(look, key, value)


def _number(text):
    """A JSON number literal as int or float; a literal too long to be a setting is refused (a 400-digit
    integer would not even convert to float)."""
    if len(text) > MAX_DIGITS:
        raise PresetError(f"number {text[:12]}... has {len(text)} characters: a preset value has at most {MAX_DIGITS}")
    return float(text) if any(c in text for c in ".eE") else int(text)


def _no_constant(text):
    raise PresetError(f"{text} is not a number JSON allows: a preset value must be finite")


def load(path) -> dict:
    """A preset file's JSON (UTF-8, with or without a byte-order mark), or PresetError."""
    try:
        if os.path.getsize(path) > MAX_BYTES:
            raise PresetError(f"{path} is larger than {MAX_BYTES >> 10} KiB: not a preset")
        with open(path, encoding="utf-8-sig") as f:
            return json.load(f, parse_int=_number, parse_float=_number, parse_constant=_no_constant)
    except (OSError, UnicodeDecodeError) as e:
        raise PresetError(f"cannot read preset {path}: {e}") from e
    except json.JSONDecodeError as e:
        raise PresetError(f"{path} is not valid JSON (line {e.lineno}): {e.msg}") from e
    except RecursionError as e:
        raise PresetError(f"{path} nests arrays or objects too deeply: not a preset") from e


def save(look, path, name="") -> None:
    write_bytes_atomic(path, (json.dumps(to_dict(look, name), indent=2, ensure_ascii=False) + "\n").encode())


def _listed(folder) -> dict:
    """Preset name -> path of the JSON files in ``folder``."""
    return {display_name(f): os.path.join(folder, f) for f in sorted(os.listdir(folder))
            if f.endswith(".json") and not f.startswith(".")}


def library() -> dict:
    """Bundled presets: name -> path."""
    return _listed(LIBRARY)


def user_presets(folder) -> dict:
    """The artist's saved presets in ``folder``: name -> path."""
    return _listed(folder) if folder and os.path.isdir(folder) else {}


def _normal(name) -> str:
    return unicodedata.normalize("NFC", name.strip())


def file_name(name) -> str:
    """A preset name as its file stem: the name (NFC), with '%', the characters Windows, macOS or Linux
    refuse in a file name, and leading or trailing dots and spaces percent-encoded; ``display_name``
    reverses it, so that distinct names get distinct files."""
    name = _normal(name)
    if not name:
        raise PresetError("the preset name is empty: type a name")
    if len(name) > MAX_NAME:
        raise PresetError(f"the preset name is {len(name)} characters long: use at most {MAX_NAME}")
    stem = _UNSAFE.sub(lambda m: _escaped(m.group()), name)
    if stem.split(".")[0].upper() in _RESERVED:              # a device name on Windows: encode its first letter
        stem = _escaped(stem[0]) + stem[1:]
    return stem


def _escaped(text):
    return "".join(f"%{b:02X}" for b in text.encode())


def display_name(path) -> str:
    """The preset name of a preset file (its stem decoded, as the menu shows it)."""
    return urllib.parse.unquote(unicodedata.normalize("NFC", os.path.splitext(os.path.basename(path))[0]))


def find(name, folder) -> str:
    """The path of the preset called ``name``: the artist's own first, then the bundled ones."""
    name = _normal(name)
    path = user_presets(folder).get(name) or library().get(name)
    if path is None:
        known = ", ".join(sorted({**library(), **user_presets(folder)}))
        raise PresetError(f"no preset named {name!r}; known: {known}")
    return path


def _stored_name(path):
    """The name a preset file stores (NFC), or None for a file that holds no readable preset."""
    try:
        data = load(path)
    except PresetError:
        return None
    name = data.get("name") if isinstance(data, dict) else None
    return _normal(name) if isinstance(name, str) else None


def add(look, name, folder) -> str:
    """Save the settings as the artist's preset ``name`` (replacing the preset of that name); returns its
    path.  A file of that name holding another preset (a case-insensitive file system maps 'Café' and
    'CAFÉ' to one file) is a PresetError, not overwritten."""
    name = _normal(name)
    path = os.path.join(folder, file_name(name) + ".json")
    if os.path.exists(path) and _stored_name(path) != name:
        raise PresetError(f"the preset name {name!r} needs the file {os.path.basename(path)}, which holds "
                          f"{_stored_name(path)!r}: choose another name or remove that preset first")
    os.makedirs(folder, exist_ok=True)
    save(look, path, name)
    return path


def remove(name, folder) -> None:
    """Delete the artist's preset ``name``; the bundled looks cannot be removed."""
    path = user_presets(folder).get(_normal(name))
    if path is None:
        raise PresetError(f"{name!r} is bundled with the add-on and cannot be removed" if name in library()
                          else f"no saved preset named {name!r}")
    os.remove(path)
