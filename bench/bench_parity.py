"""Decomposed parity with Cycles (docs/validation.md): each stage of our renderer against Cycles'
Principled Hair (Chiang, absorption matched) on the same scene, so a difference is pinned to a stage.

Stages: the BSDF alone (white furnace on a flat patch of separated strands, per hair colour and view
elevation, beside the albedo of our exact model against Chiang's: the model's share of the difference),
coverage (alpha of that patch), unshadowed single scattering (head grooms; Cycles: hair
and head visible to camera rays only, direct light), visibility (shadowed / unshadowed single scattering),
everything (Cycles 64 bounces against single + shadows + multiple scattering), and the MS gain (full /
shadowed single) per channel.  On the head grooms the unshadowed stage is split at a sample of dense
hair pixels by the Chiang oracle (precompute/chiang.py) evaluated at our G-buffer's strand frames under
the map as directional lights: our exact model / Chiang (the models), our render / our exact model
(closed form and fit), Cycles / Chiang (what Cycles' strands there see that our frames do not).  Figures: mean colour ratio ours / Cycles per channel over the hair
pixels, and the 4x4-block relative RMSE, each beside Cycles' own two-seed noise floor (seed 1 against
seed 0 with the same metric).  Cycles renders are cached under bench/cache/ by their settings.

Writes bench/results/parity.md and parity_<case>.png (Cycles | ours | difference per stage).
Usage: bench_parity.py [--quick] [--samples N] [--size PX]
"""
import argparse
import hashlib
import json
import os

import common

common.load_package()
import numpy as np  # noqa: E402

from hair_lookdev.addon import cycles, demo, extract  # noqa: E402
from hair_lookdev.addon.render_setup import ensure_gpu_context  # noqa: E402
from hair_lookdev.precompute import chiang, ground_truth, image_compare as compare, images, marschner, principled, srbf  # noqa: E402
from hair_lookdev.precompute.params import HairParams  # noqa: E402

CACHE = os.path.join(common.ROOT, "bench", "cache")
CACHE_VERSION = 2               # bump when the Cycles setup of a stage changes (cycles.render_stage)
LOOKS = {"blond": (0.12, 0.2, 0.4), "brown": (0.6, 1.1, 2.0), "dark": (2.5, 3.4, 4.6)}
# (case, head_groom arguments, HDRI, world rotation about z in degrees, strength, look)
HEAD_CASES = (
    ("straight", dict(n_strands=6000, length=0.28, seed=11), "forest", 0.0, 1.0, "brown"),
    ("curly", dict(n_strands=6000, length=0.24, curl=0.02, seed=12), "city", 120.0, 1.3, "blond"),
    ("long", dict(n_strands=8000, length=0.42, seed=13), "courtyard", 250.0, 1.0, "dark"),
)
FURNACE = (("blond", 0.0), ("blond", 35.0), ("dark", 0.0), ("dark", 35.0))
N_LIGHTS = 40
SPLIT_PIXELS = 120              # dense hair pixels of a head groom at which the unshadowed stage is split
SPLIT_MAP = (48, 96)            # the map as this many directional lights for that split


def cycles_render(scene, key, stage, seed, samples):
    """Cycles' image of a stage, cached under bench/cache/ by its settings."""
    os.makedirs(CACHE, exist_ok=True)
    tag = hashlib.sha1(json.dumps([key, stage, seed, samples, CACHE_VERSION]).encode())
    path = os.path.join(CACHE, f"{tag.hexdigest()[:16]}.exr")
    if os.path.isfile(path):
        return cycles.read_render(path)
    return cycles.render_stage(scene, path, stage, samples, seed)


def figures(ours, ref, ref2, mask):
    """(mean ratio per channel, block RMSE) of ours against Cycles, and the same of Cycles' seed 1 against
    its seed 0 (the noise floor)."""
    return (compare.mean_ratio(ours, ref, mask), compare.block_rmse(ours, ref, mask),
            compare.mean_ratio(ref2, ref, mask), compare.block_rmse(ref2, ref, mask))


def sphere_rule(n_theta=160, n_phi=320):
    """Directions and solid angles of a Gauss-Legendre (in sin theta) x uniform (phi) rule on the sphere."""
    z, w = np.polynomial.legendre.leggauss(n_theta)
    z, phi = np.meshgrid(z, (np.arange(n_phi) + 0.5) / n_phi * 2.0 * np.pi, indexing="ij")
    r = np.sqrt(1.0 - z * z)
    dirs = np.stack([r * np.cos(phi), r * np.sin(phi), z], -1)
    return dirs.reshape(-1, 3), np.repeat(w * 2.0 * np.pi / n_phi, n_phi)


def albedos(prm, theta_o):
    """(our exact model's albedo, Chiang's, Chiang's TRRT+ share) of one fibre at theta_o
    (RGB): the white furnace without a renderer."""
    dirs, w = sphere_rule()
    u, v = np.array([[0.0, np.sin(theta_o), np.cos(theta_o)]]), np.array([[1.0, 0.0, 0.0]])
    wo = np.array([[0.0, 1.0, 0.0]])
    ours = ground_truth.directional_reference(prm, dirs, w, u, v, wo)[0]
    c_prm = chiang.ChiangParams.from_inputs(principled.to_principled(prm))
    theta_i, phi_i = marschner.hair_angles(dirs, u, v)
    phi_o = marschner.hair_angles(wo, u, v)[1]
    f = lambda lobes: np.einsum("kc,k->c", chiang.scattering_cos(theta_i, phi_i - phi_o, theta_o, c_prm, lobes), w)
    total = f((0, 1, 2, 3))
    return ours, total, float((f((3,)) / total).max())


def split_unshadowed(prm, world, cam, gb, mask, ours, ref):
    """The unshadowed stage split at SPLIT_PIXELS dense hair pixels (docs/validation.md §4.3) ->
    [(label, RGB ratio)]: the models, our renderer against our model, Cycles against Chiang there."""
    env, rotation, strength = world
    dense = mask & (ours["unshadowed"][..., 3] > 0.98) & (ref[..., 3] > 0.98)
    idx = np.argwhere(dense)
    idx = idx[np.random.default_rng(1).choice(len(idx), min(SPLIT_PIXELS, len(idx)), replace=False)]
    u = gb["tangent"][idx[:, 0], idx[:, 1], :3]
    u = u / np.linalg.norm(u, axis=-1, keepdims=True)
    v = gb["normal"][idx[:, 0], idx[:, 1], :3]
    v = v - u * np.sum(u * v, -1, keepdims=True)
    v = v / np.linalg.norm(v, axis=-1, keepdims=True)
    wo = np.asarray(cam.matrix_world.translation)[None] - gb["position"][idx[:, 0], idx[:, 1], :3]
    wo = wo / np.linalg.norm(wo, axis=-1, keepdims=True)
    small = env.downsample(*SPLIT_MAP)
    dirs = small.directions.reshape(-1, 3) @ rotation
    w = (small.radiance * small.solid_angles[..., None]).reshape(-1, 3) * strength
    exact = ground_truth.directional_reference(prm, dirs, w, u, v, wo)
    c_prm = chiang.ChiangParams.from_inputs(principled.to_principled(prm))
    theta_o, phi_o = marschner.hair_angles(wo, u, v)
    oracle = []
    for k in range(len(idx)):
        theta_i, phi_i = marschner.hair_angles(dirs, u[k][None], v[k][None])
        oracle.append(np.einsum("kc,kc->c", chiang.scattering_cos(theta_i, phi_i - phi_o[k], float(theta_o[k]),
                                                                  c_prm), w))
    oracle = np.array(oracle)
    rendered, cyc = (x[idx[:, 0], idx[:, 1], :3] for x in (ours["unshadowed"], ref))
    tag = f"{len(idx)} dense pixels"
    return [(f"unshadowed split ({tag}): our exact model / Chiang at our frames", exact.sum(0) / oracle.sum(0)),
            (f"unshadowed split ({tag}): our render / our exact model", rendered.sum(0) / exact.sum(0)),
            (f"unshadowed split ({tag}): Cycles / Chiang at our frames", cyc.sum(0) / oracle.sum(0))]


def fmt3(v):
    return " ".join(f"{x:.2f}" for x in v)


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--quick", action="store_true")
    ap.add_argument("--samples", type=int, default=512)
    ap.add_argument("--size", type=int, default=128)
    args = ap.parse_args()
    ensure_gpu_context()
    samples, size = (64, 64) if args.quick else (args.samples, args.size)
    rows, panels = [], {}
    for look, elevation in FURNACE:
        prm = HairParams(sigma_a=LOOKS[look])
        scene, hair, cam, tris = cycles.patch_scene(prm, elevation, size)
        lights = srbf.fit_srbf(np.ones((64, 128, 3), np.float32), 8)[0]
        ref, ref2 = (cycles_render(scene, ["furnace", look, elevation, size], "unshadowed", s, samples)
                     for s in (0, 1))
        ours = cycles.our_stages(hair, cam, tris, prm, lights, size)[0]["unshadowed"]
        region = ref[..., 3] > -1.0
        unpre = [x[region, :3].sum(0) / max(x[region, 3].sum(), 1e-12) for x in (ours, ref, ref2)]
        rows.append((f"furnace {look} {elevation:.0f} deg", "BSDF energy (radiance / alpha)",
                     fmt3(unpre[0] / unpre[1]), "-", fmt3(unpre[2] / unpre[1]), "-"))
        ours_a, chiang_a, trrt = albedos(prm, -np.radians(elevation))
        rows.append((f"furnace {look} {elevation:.0f} deg", "model: albedo of our exact model / Chiang's "
                     f"(Chiang's TRRT+ {100 * trrt:.1f} % of it)", fmt3(ours_a / chiang_a), "-", "-", "-"))
        alpha = [x[region, 3].mean() for x in (ours, ref, ref2)]
        rows.append((f"furnace {look} {elevation:.0f} deg", "coverage (alpha)", f"{alpha[0] / alpha[1]:.3f}", "-",
                     f"{alpha[2] / alpha[1]:.3f}", "-"))
        print(rows[-2], rows[-1], flush=True)
    prm = HairParams(sigma_a=LOOKS["dark"])
    scene, hair, cam, tris = cycles.patch_scene(prm, 0.0, 64, roll_deg=30.0)
    ref, ref2 = (cycles_render(scene, ["edges", 64], "unshadowed", s, 1024) for s in (0, 1))
    ours = cycles.our_stages(hair, cam, tris, prm, srbf.fit_srbf(np.ones((64, 128, 3), np.float32), 8)[0], 64)[0]
    rms = [float(np.sqrt(np.mean(np.square(x[..., 3] - ref[..., 3])))) for x in (ours["unshadowed"], ref2)]
    rows.append(("strands at 30 deg in the image, 64 px, 1024 spp", "per-pixel RMS of alpha (strand edges)",
                 f"{rms[0]:.4f}", "-", f"{rms[1]:.4f}", "-"))
    print(rows[-1], flush=True)
    for case, groom_args, hdri, rot, strength, look in HEAD_CASES:
        prm = HairParams(sigma_a=LOOKS[look])
        groom_args = dict(groom_args, n_strands=groom_args["n_strands"] // (4 if args.quick else 1))
        scene, hair, cam, tris = cycles.head_scene(demo.bundled_hdri(hdri), prm=prm, size=size, rotation_z_deg=rot,
                                                   strength=strength, **groom_args)
        key = [case, groom_args, hdri, rot, strength, look, size]
        ref = {st: [cycles_render(scene, key, st, s, samples) for s in (0, 1)] for st in cycles.STAGES}
        env, rotation, strength_ = extract.environment_from_world(scene.world)
        lights = srbf.fit_srbf_cached(env, N_LIGHTS)[0].rotated(rotation).scaled(strength_)
        ours, mask, gb = cycles.our_stages(hair, cam, tris, prm, lights, size)
        name = f"{case} ({look}, {hdri} {rot:.0f} deg)"
        rows.extend((name, label, fmt3(v), "-", "-", "-") for label, v in
                    split_unshadowed(prm, (env, rotation, strength_), cam, gb, mask, ours, ref["unshadowed"][0]))
        for st, label in (("unshadowed", "unshadowed single"), ("shadowed", "shadowed single"),
                          ("full", "everything")):
            m, e, m2, e2 = figures(ours[st], ref[st][0], ref[st][1], mask)
            rows.append((name, label, fmt3(m), f"{e:.3f}", fmt3(m2), f"{e2:.3f}"))
        vis = [compare.mean_ratio(o["shadowed"], o["unshadowed"], mask) for o in
               (ours, {k: v[0] for k, v in ref.items()}, {k: v[1] for k, v in ref.items()})]
        rows.append((name, "visibility (shadowed / unshadowed)", fmt3(vis[0] / vis[1]), "-",
                     fmt3(vis[2] / vis[1]), "-"))
        gain = [compare.mean_ratio(o["full"], o["shadowed"], mask) for o in
                (ours, {k: v[0] for k, v in ref.items()}, {k: v[1] for k, v in ref.items()})]
        rows.append((name, "MS gain (full / shadowed single): ours / Cycles", fmt3(gain[0] / gain[1]), "-",
                     fmt3(gain[2] / gain[1]), "-"))
        rows.append((name, "MS gain, Cycles (R G B)", fmt3(gain[1]), "-", "-", "-"))
        for r_ in rows[-9:]:
            print(r_, flush=True)
        panels[case] = (ours, {k: v[0] for k, v in ref.items()}, mask)
    header = ("scene", "stage", "ours / Cycles, mean colour (R G B)", "4x4-block rel. RMSE",
              "Cycles seed 1 / seed 0 (noise floor)", "floor block RMSE")
    common.save_text("parity.md", f"# Decomposed parity with Cycles, {size} px, {samples} spp, {N_LIGHTS} SRBF lights\n\n"
                     "Cycles: Principled Hair (Chiang, absorption as ours), THICK curves, 1 px box filter, "
                     "no clamping; the head is black diffuse.  Mean colours over the pixels whose nearest strand "
                     "covers at least half the pixel in our render.\n\n" + common.markdown_table(header, rows))
    save_panels(panels)


def save_panels(panels):
    """Per case: rows unshadowed, shadowed, full, visibility; columns Cycles | ours | |difference|."""
    for case, (ours, ref, mask) in panels.items():
        scale = np.percentile(ref["full"][..., :3].max(-1)[mask], 99)
        rows = []
        for st in ("unshadowed", "shadowed", "full"):
            a, b = ref[st][..., :3] / scale, ours[st][..., :3] / scale
            rows.append(np.concatenate([a, b, np.abs(a - b)], 1))
        va, vb = compare.block_ratio(ref["shadowed"], ref["unshadowed"], mask), compare.block_ratio(ours["shadowed"], ours["unshadowed"], mask)
        up = [np.kron(x, np.ones((compare.BLOCK, compare.BLOCK)))[..., None].repeat(3, -1) for x in (va, vb, np.abs(va - vb))]
        h = rows[0].shape[0]
        rows.append(np.concatenate([np.pad(u, ((0, h - u.shape[0]), (0, h - u.shape[1]), (0, 0))) for u in up], 1))
        images.write_png(os.path.join(common.RESULTS, f"parity_{case}.png"), np.clip(np.concatenate(rows, 0), 0, 1))


if __name__ == "__main__":
    main()
