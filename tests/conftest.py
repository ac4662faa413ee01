"""Shared fixtures: the official Baxter description (a test reference only) and a finalized plant."""

import os
from pathlib import Path

import pytest
from hypothesis import settings

# CI runs the property tests on a fixed set of examples (reproducible verdicts); locally they
# explore new examples on every run.
settings.register_profile("ci", derandomize=True, deadline=None)
if os.environ.get("CI"):
    settings.load_profile("ci")

REFERENCE = Path(__file__).resolve().parents[1] / ".." / "shared" / "reference" / "baxter_common"
OFFICIAL_URDF = REFERENCE / "baxter_description" / "urdf" / "baxter.urdf"


@pytest.fixture(scope="session")
def official_urdf_text():
    """The official URDF with visuals, collisions and transmissions removed (Drake cannot parse its meshes)."""
    if not OFFICIAL_URDF.is_file():
        pytest.skip(f"official Baxter description not found at {OFFICIAL_URDF.resolve()} "
                    "(only the project's CI machines have it)")
    import re
    text = OFFICIAL_URDF.read_text()
    for tag in ("visual", "collision", "transmission"):
        text = re.sub(rf"<{tag}\b.*?</{tag}>", "", text, flags=re.S)
    return re.sub(r"<gravity>.*?</gravity>", "", text)


@pytest.fixture(scope="session")
def baxter_plant():
    """Our Baxter in a finalized continuous MultibodyPlant, with a default context."""
    from pydrake.multibody.plant import MultibodyPlant

    from drake_baxter.robot.model import add_baxter

    plant = MultibodyPlant(0.0)
    instances = add_baxter(plant)
    plant.Finalize()
    return plant, instances, plant.CreateDefaultContext()
