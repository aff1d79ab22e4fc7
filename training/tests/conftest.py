"""Fixtures shared by the test modules."""
import pytest


@pytest.fixture(scope="module")
def template(tmp_path_factory):
    """The shipped head built into a fresh folder (template.glb, regions.json), once per module."""
    from facepolicy.template import build_template, default_glb

    return build_template(default_glb(), tmp_path_factory.mktemp("template"))
