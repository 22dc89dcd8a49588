"""Background-bpy fixtures: one GPU context and one renderer per test session (tests/conftest.py has
already pointed Blender's user folders at a temporary directory)."""
import bpy  # noqa: F401  (first import after the environment is set)
import pytest

from hair_lookdev.addon.render_setup import ensure_gpu_context
from hair_lookdev.addon.render.renderer import HairRenderer
from hair_lookdev.precompute import tables


@pytest.fixture(scope="session")
def tabs():
    return tables.load_or_bake()[0]


@pytest.fixture(scope="session")
def renderer(tabs):
    return HairRenderer(tabs)


@pytest.fixture(scope="session", autouse=True)
def gpu_context():
    """Every renderer a test builds needs the context (addon/render never creates it)."""
    ensure_gpu_context()


@pytest.fixture
def clean_scene(gpu_context):
    bpy.ops.wm.read_factory_settings(use_empty=True)
    bpy.context.scene.view_settings.view_transform = 'Standard'
    yield bpy.context.scene
