"""Procedural grooms written with numpy (the demo's default hair, test and benchmark grooms), and
their Blender objects.  No third-party hair data: every strand is generated here, seeded.
"""
from __future__ import annotations

import numpy as np

HEAD_RADIUS = 0.1


def _fibonacci_sphere(n, rng):
    i = np.arange(n) + rng.uniform(0.0, 1.0, n)
    z = 1.0 - 2.0 * i / n
    phi = np.pi * (3.0 - np.sqrt(5.0)) * np.arange(n)
    r = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    return np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)


def head_groom(n_strands=10000, points=24, length=0.28, curl=0.0, seed=1):
    """Strands rooted on the scalp of a sphere of HEAD_RADIUS at the origin (face towards -Y), grown
    along the normal, bent by gravity and kept outside the head; ``curl`` > 0 adds helical curls.
    Returns (positions (N * points, 3) float32, offsets (N + 1,) int32, radius per point)."""
    rng = np.random.default_rng(seed)
    n = rng.permutation(_fibonacci_sphere(4 * n_strands, rng))
    scalp = (n[:, 2] > -0.15) & ~((n[:, 1] < -0.35) & (n[:, 2] < 0.55))
    n = n[scalp][:n_strands]
    count = len(n)
    step = length / (points - 1) * rng.uniform(0.8, 1.2, count)[:, None]
    pos = np.empty((count, points, 3))
    pos[:, 0] = n * HEAD_RADIUS
    gravity = np.array([0.0, 0.0, -1.0])
    comb = gravity - (n @ gravity)[:, None] * n                # combed down the scalp, away from the crown
    radial = n * np.array([1.0, 1.0, 0.0])
    comb = comb + 0.3 * radial
    comb /= np.maximum(np.linalg.norm(comb, axis=1, keepdims=True), 1e-9)
    d = 0.35 * n + comb
    d /= np.linalg.norm(d, axis=1, keepdims=True)
    phase = rng.uniform(0.0, 2 * np.pi, count)
    for k in range(1, points):
        d = d + 0.22 * gravity
        d /= np.linalg.norm(d, axis=1, keepdims=True)
        p = pos[:, k - 1] + step[:, 0:1] * d
        r = np.linalg.norm(p, axis=1, keepdims=True)
        p = np.where(r < 1.03 * HEAD_RADIUS, p / r * 1.03 * HEAD_RADIUS, p)     # stay outside the head
        pos[:, k] = p
        d = (pos[:, k] - pos[:, k - 1]) / np.maximum(np.linalg.norm(pos[:, k] - pos[:, k - 1], axis=1,
                                                                    keepdims=True), 1e-12)
    if curl > 0.0:
        t = np.linspace(0.0, 1.0, points)
        a = np.cross(d, np.array([0.0, 0.0, 1.0]) + 1e-3)
        a /= np.linalg.norm(a, axis=1, keepdims=True)
        b = np.cross(d, a)
        ang = phase[:, None] + 2 * np.pi * 6.0 * t[None, :]
        amp = curl * t[None, :, None]
        pos += amp * (np.cos(ang)[..., None] * a[:, None] + np.sin(ang)[..., None] * b[:, None])
    pos += rng.normal(0.0, 0.0008, pos.shape) * np.linspace(0.0, 1.0, points)[None, :, None]
    offsets = (np.arange(count + 1) * points).astype(np.int32)
    radius = np.full(count * points, 0.00008, np.float32) * np.repeat(np.linspace(1.0, 0.4, points)[None],
                                                                        count, 0).ravel()
    return pos.reshape(-1, 3).astype(np.float32), offsets, radius.astype(np.float32)


def straight_groom(n_strands=1000, points=16, length=0.2, seed=2):
    """Straight parallel strands hanging from a 10 cm square patch (a hair swatch)."""
    rng = np.random.default_rng(seed)
    xy = rng.uniform(-0.05, 0.05, (n_strands, 2))
    t = np.linspace(0.0, 1.0, points)
    pos = np.zeros((n_strands, points, 3))
    pos[..., 0] = xy[:, 0:1]
    pos[..., 1] = xy[:, 1:2] * 0.2
    pos[..., 2] = 0.1 - length * t[None, :]
    offsets = (np.arange(n_strands + 1) * points).astype(np.int32)
    return pos.reshape(-1, 3).astype(np.float32), offsets, np.full(n_strands * points, 0.00006, np.float32)


def make_curves_object(name, positions, offsets, radius=None, collection=None, attributes=None):
    """A Blender Curves object holding the given strands (object space = world space); ``attributes``
    maps a name to (domain, values): (n,) values make a FLOAT attribute, (n, 3) a FLOAT_VECTOR."""
    import bpy
    cv = bpy.data.hair_curves.new(name)
    sizes = np.diff(np.asarray(offsets)).tolist()
    if sizes:
        cv.add_curves(sizes)
        cv.position_data.foreach_set("vector", np.ascontiguousarray(positions, np.float32).ravel())
        if radius is not None:
            att = cv.attributes.get("radius") or cv.attributes.new("radius", 'FLOAT', 'POINT')
            att.data.foreach_set("value", np.ascontiguousarray(radius, np.float32))
        for att_name, (domain, values) in (attributes or {}).items():
            values = np.ascontiguousarray(values, np.float32)
            scalar = values.ndim == 1
            att = cv.attributes.new(att_name, 'FLOAT' if scalar else 'FLOAT_VECTOR', domain)
            att.data.foreach_set("value" if scalar else "vector", values.ravel())
    obj = bpy.data.objects.new(name, cv)
    (collection or bpy.context.scene.collection).objects.link(obj)
    return obj
