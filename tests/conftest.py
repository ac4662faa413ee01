"""Shared fixtures: the official Baxter description (a test reference only) and a finalized plant; and
which tests run alone (``serial``)."""

import os
from pathlib import Path

import pytest
from hypothesis import settings

# CI runs the property tests on a fixed set of examples (reproducible verdicts); locally they
# explore new examples on every run.
settings.register_profile("ci", derandomize=True, deadline=None)
if os.environ.get("CI"):
    settings.load_profile("ci")

# Tests that keep wall-clock time (processes paced in real time, a browser, a roscore, Ctrl-C timing,
# benchmarks): `bash tools/run test` runs them after the others, one at a time, with nothing beside
# them; the others share the machine's cores (pytest-xdist).
SERIAL_MODULES = {"test_bench", "test_live_input", "test_ros_bridge", "test_ros_end_to_end", "test_roscore",
                  "test_signals", "test_socket_ends", "test_socket_link", "test_teleop_browser", "test_teleop_live",
                  "test_transport", "test_two_processes"}


def pytest_collection_modifyitems(config, items):
    for item in items:
        if item.module.__name__.rsplit(".", 1)[-1] in SERIAL_MODULES:
            item.add_marker(pytest.mark.serial)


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
