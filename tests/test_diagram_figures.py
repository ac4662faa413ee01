"""drake-baxter diagram: the stations at depth one, one figure per station, unconnected ports hidden."""

import re
import shutil

import pytest

from drake_baxter.jobs.diagram import hide_unconnected_ports, write_diagrams
from drake_baxter.scenario import load_scenario
from drake_baxter.stations.teleop import STATIONS, build_teleop_diagram


def _ports(dot: str, node: str) -> set[str]:
    block = re.search(rf"^{node} \[shape=none, border=0, label=<\n(.*?)\n>\];$", dot, re.M | re.S).group(1)
    return set(re.findall(r'PORT="([uy]\d+)"', block))


def test_only_connected_ports_stay():
    """The robot station's plant keeps exactly the ports an edge uses (of its ~50), and every edge
    still has both of its ends."""
    robot = build_teleop_diagram(load_scenario(), log=False).stations["robot"]
    dot = robot.GetGraphvizString(max_depth=1)
    plant = re.findall(r"^(s\d+) \[shape=none", dot[: dot.index("<B>MultibodyPlant</B>")], re.M)[-1]
    edges = [line for line in dot.splitlines() if "->" in line]
    used = {port for node, port in re.findall(r"(s\d+):([uy]\d+)", "\n".join(edges)) if node == plant}
    # the arms (their state, efforts, contact torques), the grippers, the head, the query and the state
    assert len(_ports(dot, plant)) > 40 and len(used) < 22
    hidden = hide_unconnected_ports(dot)
    assert _ports(hidden, plant) == used
    assert [line for line in hidden.splitlines() if "->" in line] == edges


@pytest.mark.parametrize("suffix", [".dot", ".svg"])
def test_writes_the_top_level_and_each_station(tmp_path, suffix):
    """Four files: the top level (the three stations) and one per station; .svg needs Graphviz,
    which the test command installs (without it the DOT source is written)."""
    if suffix == ".svg" and shutil.which("dot") is None:
        pytest.skip("Graphviz `dot` not installed (`bash tools/run test` installs it as root)")
    paths = write_diagrams(load_scenario(), tmp_path / f"teleop{suffix}")
    assert [p.name for p in paths] == [f"teleop{suffix}"] + [f"teleop_{s}{suffix}" for s in STATIONS]
    top = paths[0].read_text()
    for station in STATIONS:
        assert f"name={station}" in top
    assert "right.q_command" in top and "MultibodyPlant" not in top  # depth one: stations as blocks
    assert "MultibodyPlant" in paths[3].read_text()
