"""External check (issue 4): the demo groom (3000 strands) under the forest HDRI rendered by Cycles with
the Principled Hair BSDF (absorption matched to ours), 64 bounces and direct light only, against our
renders with and without multiple scattering.  The models differ (Chiang vs Marschner, path tracing vs
dual scattering), so the test asserts that multiple scattering moves our image toward Cycles, and that
the brightening it brings (ours with / without MS) is within 30 % of Cycles' (64 bounces / direct) per
channel.  bench/bench_cycles.py writes the figures for 10k strands and three hair colours: there our
single scattering alone is already 1.7-2.1x Cycles' direct light (a single-scattering model difference,
also without self-shadowing on either side), so the absolute error grows with MS there while the gain
still follows Cycles' (blond red 2.35 vs 2.76, auburn 1.26 vs 1.53, dark 1.07 vs 1.11)."""
import bpy
import numpy as np

from hair_lookdev.addon import cycles, demo, extract
from hair_lookdev.addon.opacity_maps import ShadowSettings
from hair_lookdev.addon.renderer import HairRenderer, beauty
from hair_lookdev.precompute import srbf
from hair_lookdev.precompute.params import HairParams

LIGHT_HAIR = HairParams(sigma_a=(0.15, 0.25, 0.45))


def compare(reference, ours):
    """(relative RMSE, worst relative error of the mean colour) over pixels covered in both."""
    mask = (reference[..., 3] > 0.5) & (ours[..., 3] > 0.5)
    ref, got = reference[mask, :3], ours[mask, :3]
    rmse = float(np.sqrt(np.mean(np.square(got - ref))) / np.mean(ref))
    colour = float(np.max(np.abs(got.mean(axis=0) / ref.mean(axis=0) - 1.0)))
    return rmse, colour


def test_multiple_scattering_moves_toward_cycles(gpu_context, tabs, tmp_path):
    size = 80
    scene, hair, cam, head = demo.build_scene(demo.bundled_hdri("forest"), 3000)
    hair.data.materials.append(cycles.hair_material("Reference", LIGHT_HAIR))
    bpy.data.objects["Head"].is_holdout = True
    scene.render.resolution_x = scene.render.resolution_y = size
    reference = cycles.render_reference(scene, str(tmp_path / "cycles.exr"), samples=96, bounces=64)
    direct = cycles.render_reference(scene, str(tmp_path / "direct.exr"), samples=96, bounces=0)
    env, rotation, strength = extract.environment_from_world(scene.world)
    lights = srbf.fit_srbf_cached(env, 30)[0].rotated(rotation).scaled(strength)
    renderer = HairRenderer(tabs, ShadowSettings(size=128))
    renderer.set_geometry(extract.hair_from_object(hair, bpy.context.evaluated_depsgraph_get()))
    renderer.set_occluders(head)
    view_proj, eye, pixel = extract.camera_view(cam, size, size)
    errors, ours = {}, {}
    for name, multiple in (("single", False), ("single + multiple", True)):
        renderer.set_lighting(LIGHT_HAIR, lights, multiple=multiple, shadows=True)
        ours[name] = beauty(renderer.render(view_proj, eye, size, size, pixel))
        errors[name] = compare(reference, ours[name])
    for name, (rmse, colour) in errors.items():
        print(f"vs Cycles (64 bounces), {name}: relative RMSE {rmse:.3f}, mean-colour error {colour:.3f}")
    assert errors["single + multiple"][0] < errors["single"][0]
    assert errors["single + multiple"][1] < errors["single"][1]
    mask = (reference[..., 3] > 0.5) & (ours["single"][..., 3] > 0.5)
    cycles_gain = reference[mask, :3].mean(axis=0) / direct[mask, :3].mean(axis=0)
    our_gain = ours["single + multiple"][mask, :3].mean(axis=0) / ours["single"][mask, :3].mean(axis=0)
    print("multiple-scattering gain per channel: Cycles", cycles_gain, "ours", our_gain)
    np.testing.assert_allclose(our_gain, cycles_gain, rtol=0.3)
