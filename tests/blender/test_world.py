"""Light from any world (docs/lighting.md): worlds that are not one Environment Texture are baked by
Cycles into a map; the bake agrees with the fast path on the same world, follows mixes, adds, colour mixes
and Light Path switches as Cycles lights with them (powers computed from the image file and the colours),
and a Sky Texture's fit lights a diffuse plane as Cycles' render of the same world does.  Every world
renders a finite frame."""
import math
import os
import tempfile
import warnings

import bpy
import numpy as np
import pytest

import support
from test_render import vertical_strands
from hair_lookdev.addon import extract, world_bake
from hair_lookdev.addon.cycles import render_reference
from hair_lookdev.addon.render.composite import beauty
from hair_lookdev.precompute import envmap, srbf
from hair_lookdev.precompute.params import HairParams

FOUR_PI = 4.0 * math.pi
GREY = (0.3, 0.5, 0.8)


def new_world(name="W"):
    world = bpy.data.worlds.new(name)
    world.use_nodes = True
    return world, world.node_tree.nodes, world.node_tree.links


def env_texture(nodes, hdri="city"):
    tex = nodes.new('ShaderNodeTexEnvironment')
    tex.image = bpy.data.images.load(support.hdri_path(hdri), check_existing=True)
    return tex


def background(nodes, links, colour_socket=None, colour=GREY, strength=1.0):
    bg = nodes.new('ShaderNodeBackground')
    bg.inputs["Color"].default_value = (*colour, 1.0)
    bg.inputs["Strength"].default_value = strength
    if colour_socket is not None:
        links.new(colour_socket, bg.inputs["Color"])
    return bg


def to_output(nodes, links, shader_socket):
    links.new(shader_socket, nodes["World Output"].inputs["Surface"])


def image_power(hdri="city"):
    return envmap.EnvMap.from_file(support.hdri_path(hdri)).power()


def plain_world():
    world, nodes, _ = new_world("Plain")
    nodes["Background"].inputs["Color"].default_value = (*GREY, 1.0)
    return world, FOUR_PI * np.array(GREY)


def mix_shader_world(f=0.9):
    world, nodes, links = new_world("MixShader")
    mix = nodes.new('ShaderNodeMixShader')
    mix.inputs["Fac"].default_value = f
    links.new(background(nodes, links, env_texture(nodes).outputs["Color"]).outputs[0], mix.inputs[1])
    links.new(background(nodes, links).outputs[0], mix.inputs[2])
    to_output(nodes, links, mix.outputs[0])
    return world, (1.0 - f) * image_power() + f * FOUR_PI * np.array(GREY)


def add_shader_world():
    world, nodes, links = new_world("AddShader")
    add = nodes.new('ShaderNodeAddShader')
    links.new(background(nodes, links, env_texture(nodes).outputs["Color"], strength=2.0).outputs[0], add.inputs[0])
    links.new(background(nodes, links).outputs[0], add.inputs[1])
    to_output(nodes, links, add.outputs[0])
    return world, 2.0 * image_power() + FOUR_PI * np.array(GREY)


def mix_colour_world(f=0.3):
    world, nodes, links = new_world("MixColour")
    mix = nodes.new('ShaderNodeMix')
    mix.data_type = 'RGBA'
    mix.inputs["Factor"].default_value = f
    links.new(env_texture(nodes).outputs["Color"], mix.inputs["A"])
    mix.inputs["B"].default_value = (*GREY, 1.0)
    links.new(mix.outputs["Result"], nodes["Background"].inputs["Color"])
    return world, (1.0 - f) * image_power() + f * FOUR_PI * np.array(GREY)


def light_path_world():
    """The camera sees a grey backdrop, the light comes from the HDRI."""
    world, nodes, links = new_world("LightPath")
    mix = nodes.new('ShaderNodeMixShader')
    links.new(nodes.new('ShaderNodeLightPath').outputs["Is Camera Ray"], mix.inputs["Fac"])
    links.new(background(nodes, links, env_texture(nodes).outputs["Color"]).outputs[0], mix.inputs[1])
    links.new(background(nodes, links).outputs[0], mix.inputs[2])
    to_output(nodes, links, mix.outputs[0])
    return world, image_power()


WORLDS = {"plain colour": plain_world, "mix shader 0.9": mix_shader_world, "add shader": add_shader_world,
          "mix colour 0.3": mix_colour_world, "light path": light_path_world}


def render_frame(renderer, lights, size=48):
    """Our image of a few vertical strands under ``lights``."""
    renderer.set_geometry(extract.hair_geometry(*vertical_strands([-0.1, 0.0, 0.1], 0.01)))
    renderer.set_lighting(HairParams(), lights)
    view = extract.view_from_matrices(extract.look_at((0, -3, 0), (0, 0, 0)), extract.perspective(0.6, 1, 0.1, 10),
                                      size)
    return beauty(renderer.render(view[0], view[1], size, size, view[2]))


@pytest.mark.parametrize("case", list(WORLDS))
def test_any_world_lights_with_its_mix_and_renders(clean_scene, renderer, case):
    """A world of several nodes lights with their sum as Cycles computes it: the baked map's power is the
    power computed from the HDRI file and the colours (1 %), the fit keeps it, and the frame is finite; a
    Light Path camera switch lights with the lighting branch and says so."""
    world, expected = WORLDS[case]()
    with warnings.catch_warnings(record=True) as caught:
        warnings.simplefilter("always")
        env, rotation, strength = extract.environment_from_world(world)
    said = any("Is Camera Ray" in str(w.message) for w in caught)
    assert said == (case == "light path")
    np.testing.assert_allclose(env.power() * strength, expected, rtol=0.01)
    lights, report = srbf.fit_srbf_to_error(env, 0.0, 8)
    np.testing.assert_allclose(lights.power(), env.power(), rtol=1e-3)
    image = render_frame(renderer, lights.rotated(rotation).scaled(strength))
    assert np.all(np.isfinite(image)) and image[..., 3].max() > 0.5 and image[..., :3].max() > 0.0


def rotated_city_world(extra_node):
    """The city HDRI turned by a Mapping node at strength 2.5; ``extra_node`` puts a Mix colour node at
    factor 0 between the texture and the Background: the same light, which leaves the fast path."""
    world, nodes, links = new_world("City")
    tex = env_texture(nodes)
    mapping = nodes.new('ShaderNodeMapping')
    mapping.inputs["Rotation"].default_value = (0.0, 0.0, 0.5 * math.pi)
    links.new(nodes.new('ShaderNodeTexCoord').outputs["Generated"], mapping.inputs["Vector"])
    links.new(mapping.outputs["Vector"], tex.inputs["Vector"])
    colour = tex.outputs["Color"]
    if extra_node:
        mix = nodes.new('ShaderNodeMix')
        mix.data_type = 'RGBA'
        mix.inputs["Factor"].default_value = 0.0
        links.new(colour, mix.inputs["A"])
        colour = mix.outputs["Result"]
    links.new(colour, nodes["Background"].inputs["Color"])
    nodes["Background"].inputs["Strength"].default_value = 2.5
    return world


def seen_through(lights, width):
    """The lights convolved with a Gaussian of angular standard deviation ``width`` (power kept): the
    map as a hair lobe of that width sees it (variances add: lam^2 / 2 + width^2)."""
    lam = np.sqrt(lights.lam ** 2 + 2.0 * width ** 2)
    return srbf.SRBFLights(lights.axes, lam, srbf.SRBFLights.amplitudes(lights.light_power(), lam))


def test_the_bake_agrees_with_the_environment_texture_fast_path(clean_scene):
    """The same world through the fast path (pixels, Mapping rotation, strength) and through the bake:
    the fitted lights agree in power (1 %) and as maps seen through a 1 degree lobe, narrower than any
    lobe of the presets (2 % relative L2).  Unblurred, the city's sun alone makes them differ: Cycles reads
    the texture bilinearly, so the bake's sun is a texel wider (docs/lighting.md)."""
    fits = []
    for extra in (False, True):
        env, rotation, strength = extract.environment_from_world(rotated_city_world(extra))
        assert (np.allclose(rotation, np.eye(3)) and strength == 1.0) == extra      # the bake is in world space
        lights, _ = srbf.fit_srbf_to_error(env, 0.0, 30)
        fits.append(seen_through(lights.rotated(rotation).scaled(strength), math.radians(1.0)))
    fast, baked = fits
    np.testing.assert_allclose(baked.power(), fast.power(), rtol=0.01)
    dirs = envmap.texel_directions(256, 512)
    a, b = fast.radiance(dirs), baked.radiance(dirs)
    weight = np.sqrt(envmap.texel_solid_angles(256, 512))[..., None]
    assert np.linalg.norm((b - a) * weight) <= 0.02 * np.linalg.norm(a * weight)


def sky_world():
    world, nodes, links = new_world("Sky")
    sky = nodes.new('ShaderNodeTexSky')
    sky.sun_elevation, sky.sun_rotation = 0.5, 1.0
    links.new(sky.outputs["Color"], nodes["Background"].inputs["Color"])
    return world


def srbf_irradiance(lights, normal, n_mu=96, n_phi=96):
    """∫ L(ω) max(0, n·ω) dω of SRBF lights by Gauss-Legendre quadrature in each light's own frame
    (cos of the angle from its axis over the lobe's reach, uniform in azimuth)."""
    x, w = np.polynomial.legendre.leggauss(n_mu)
    phi = (np.arange(n_phi) + 0.5) * 2.0 * np.pi / n_phi
    total = np.zeros(3)
    for axis, lam, amp in zip(lights.axes, lights.lam, lights.amp):
        lo = max(-1.0, 1.0 - 25.0 * lam * lam)             # G < e^-50 beyond
        mu, wm = 0.5 * (x + 1.0) * (1.0 - lo) + lo, 0.5 * w * (1.0 - lo)
        t = np.cross(axis, [0.0, 0.0, 1.0] if abs(axis[2]) < 0.9 else [1.0, 0.0, 0.0])
        t /= np.linalg.norm(t)
        b = np.cross(axis, t)
        s = np.sqrt(1.0 - mu * mu)[:, None]
        d = (mu[:, None, None] * axis + s[..., None] * (np.cos(phi)[None, :, None] * t
                                                        + np.sin(phi)[None, :, None] * b))
        g = np.exp(-2.0 * (1.0 - mu) / (lam * lam))[:, None]
        cos = np.maximum(d @ normal, 0.0)
        total += amp * float(np.sum(wm[:, None] * g * cos) * 2.0 * np.pi / n_phi)
    return total


def cycles_irradiance(world, normal, samples=512):
    """E(n) as Cycles renders it: a white diffuse plane facing ``normal``, seen head-on by an orthographic
    camera, direct light only (its radiance is E / pi)."""
    scene = bpy.data.scenes.new("Irradiance")
    scene.world = world
    bpy.ops.mesh.primitive_plane_add(size=1.0)
    plane = bpy.context.active_object
    bpy.context.collection.objects.unlink(plane)
    scene.collection.objects.link(plane)
    mat = bpy.data.materials.new("White")
    mat.use_nodes = True
    mat.node_tree.nodes["Principled BSDF"].inputs["Base Color"].default_value = (1.0, 1.0, 1.0, 1.0)
    mat.node_tree.nodes["Principled BSDF"].inputs["Roughness"].default_value = 1.0
    plane.data.materials.append(mat)
    cam = bpy.data.objects.new("Cam", bpy.data.cameras.new("Cam"))
    cam.data.type, cam.data.ortho_scale = 'ORTHO', 0.2
    scene.collection.objects.link(cam)
    scene.camera = cam
    rot = np.array(normal, float)
    quat = _quat_z_to(rot)
    plane.rotation_mode = cam.rotation_mode = 'QUATERNION'
    plane.rotation_quaternion = cam.rotation_quaternion = quat
    cam.location = 2.0 * rot
    scene.render.resolution_x = scene.render.resolution_y = 4
    img = render_reference(scene, os.path.join(tempfile.mkdtemp(), "e.exr"), samples=samples, bounces=0)
    return float(np.pi) * img[..., :3].reshape(-1, 3).mean(axis=0)


def _quat_z_to(n):
    from mathutils import Vector
    return Vector((0.0, 0.0, 1.0)).rotation_difference(Vector(tuple(n)))


def test_a_sky_texture_lights_as_cycles_renders_it(clean_scene, renderer):
    """A Sky Texture world with its sun: the fit of the bake keeps the bake's power, and its irradiance on
    planes facing the six axes and the sun (the lit ones) is Cycles' own render of the same world within 2 %;
    the frame is finite."""
    world = sky_world()
    env, rotation, strength = extract.environment_from_world(world)
    lights, _ = srbf.fit_srbf_to_error(env, 0.0, 30)
    np.testing.assert_allclose(lights.power(), env.power(), rtol=1e-3)
    sun = lights.axes[np.argmax(lights.light_power().sum(axis=1))]
    normals = [*np.eye(3), *-np.eye(3), sun]
    ours = np.array([srbf_irradiance(lights, np.asarray(n)) for n in normals])
    theirs = np.array([cycles_irradiance(world, n) for n in normals])
    lit = ours.max(axis=1) > 0.05 * ours.max()
    assert lit.sum() >= 4
    np.testing.assert_allclose(ours[lit], theirs[lit], rtol=0.02)
    image = render_frame(renderer, lights)
    assert np.all(np.isfinite(image)) and image[..., :3].max() > 0.0


def test_the_world_fingerprint_follows_the_light_not_the_layout(clean_scene):
    world = sky_world()
    first = world_bake.world_fingerprint(world)
    sky = next(n for n in world.node_tree.nodes if n.bl_idname == 'ShaderNodeTexSky')
    sky.location = (300.0, 40.0)
    assert world_bake.world_fingerprint(world) == first
    sky.sun_elevation = 0.3
    assert world_bake.world_fingerprint(world) != first
    sky.sun_elevation = 0.5
    world.node_tree.nodes["Background"].inputs["Strength"].default_value = 3.0
    assert world_bake.world_fingerprint(world) != first


def hostile_maps():
    """The maps that crashed or blacked out the fit: one hot texel at 1e7-1e30 on black, a dim map with
    99.99 % of its power in one texel, a half-float sun stored as +Inf, a NaN texel."""
    maps = {}
    for exponent in (7, 10, 30):
        z = np.zeros((64, 128, 3), np.float32)
        z[20, 50] = 10.0 ** exponent
        maps[f"one texel 1e{exponent}"] = z
    dim = np.full((64, 128, 3), 1e-3, np.float32)
    dim[30, 100] = 1e5                              # 99.99 % of the map's power (asserted below)
    maps["99.99 % in a texel"] = dim
    sun = np.full((64, 128, 3), 0.5, np.float32)
    sun[10, 10] = np.inf
    maps["+Inf sun"] = sun
    nan = np.full((64, 128, 3), 0.5, np.float32)
    nan[5, 7] = np.nan
    maps["NaN texel"] = nan
    return maps


@pytest.mark.parametrize("name", list(hostile_maps()))
def test_hostile_maps_fit_and_render_a_finite_frame(clean_scene, renderer, name):
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", envmap.EnvMapWarning)
        env = envmap.EnvMap.from_array(hostile_maps()[name])
    if name == "99.99 % in a texel":
        assert env.solid_angles[30, 100] * 1e5 > 0.9999 * env.power()[0]
    for n in (2, 8):
        lights, _ = srbf.fit_srbf_to_error(env, 0.0, n)
        assert np.all(np.isfinite(lights.amp)) and np.all(np.isfinite(lights.axes))
        np.testing.assert_allclose(lights.power(), env.power(), rtol=1e-3)
        image = render_frame(renderer, lights)
        assert np.all(np.isfinite(image)) and image[..., :3].max() > 0.0
