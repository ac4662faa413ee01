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
        pytest.skip(
            f"official Baxter description not found at {OFFICIAL_URDF.resolve()} "
            "(only the project's CI machines have it)"
        )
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


@pytest.fixture
def diverging_bottle(monkeypatch):
    """Every teleoperation diagram built while it is active starts its white bottle moving at an infinite
    speed: the physics goes non-finite at the first step (a bottle that fell off a table once did, slowly)."""
    import numpy as np
    from pydrake.multibody.math import SpatialVelocity

    from drake_baxter.robot.scene import scene_object_bodies
    from drake_baxter.stations import teleop

    real = teleop.set_initial_state

    def exploding(stations, plant, instances, scenario, root_context):
        real(stations, plant, instances, scenario, root_context)
        bottle = scene_object_bodies(plant, scenario.scene)["white_bottle"]
        plant.SetFreeBodySpatialVelocity(
            plant.GetMyMutableContextFromRoot(root_context),
            bottle,
            SpatialVelocity(np.zeros(3), np.array([0.0, 0.0, np.inf])),
        )

    monkeypatch.setattr(teleop, "set_initial_state", exploding)
