"""Shared fixtures: the official Baxter description (a test reference only) and a finalized plant."""

from pathlib import Path

import pytest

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

    from drake_baxter.model import add_baxter

    plant = MultibodyPlant(0.0)
    instances = add_baxter(plant)
    plant.Finalize()
    return plant, instances, plant.CreateDefaultContext()
