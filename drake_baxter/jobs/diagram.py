"""The rendered teleoperation diagram: the three stations at a glance, then one figure per station.

``drake-baxter diagram --out diagrams/teleop_dual.svg`` writes the top level at depth one
(the stations as blocks with the ``{side}.{signal}`` ports that connect them, as Drake's
``GetGraphvizString(max_depth=1)`` draws them) to ``--out``, and each station's inside
beside it (``teleop_dual_operator.svg``, ``_network``, ``_robot``). Blocks show only their
connected ports (the plant alone has about fifty, most of them unused here); a station's
own figure shows all its exported ports (they are its interface).
Graphviz's ``dot`` renders SVG or PNG; without it the DOT source is written instead.
"""

from __future__ import annotations

import re
import shutil
import subprocess
from pathlib import Path

from drake_baxter.errors import OutputError
from drake_baxter.outputs import atomic_path, check_output_file, write_text
from drake_baxter.scenario import Scenario
from drake_baxter.stations.teleop import STATIONS, build_teleop_diagram

__all__ = ["hide_unconnected_ports", "station_figure_path", "write_diagrams"]

# A leaf system's node in Drake's DOT: "sN [shape=none, border=0, label=< <TABLE> ... </TABLE> >];"
_NODE = re.compile(r"^(s\d+) \[shape=none, border=0, label=<\n(.*?)\n>\];$", re.M | re.S)
_CELL = re.compile(r'<TD PORT="([uy])(\d+)"[^>]*>.*?</TD>', re.S)
_EDGE_END = re.compile(r"(s\d+):([uy]\d+)")


def hide_unconnected_ports(dot: str) -> str:
    """``dot`` (Drake's Graphviz) with every leaf system's unconnected ports left out of its node."""
    connected = set(_EDGE_END.findall("\n".join(line for line in dot.splitlines() if "->" in line)))

    def node(match: re.Match) -> str:
        name, table = match.group(1), match.group(2)
        header = table[: table.index("</TR>") + len("</TR>")]  # the class and name row
        cells = {"u": [], "y": []}
        for cell in _CELL.finditer(table):
            if (name, cell.group(1) + cell.group(2)) in connected:
                cells[cell.group(1)].append(cell.group(0))
        rows = []
        for i in range(max(len(cells["u"]), len(cells["y"]))):
            left = cells["u"][i] if i < len(cells["u"]) else '<TD BORDER="0"></TD>'
            right = cells["y"][i] if i < len(cells["y"]) else '<TD BORDER="0"></TD>'
            rows.append(f"<TR>\n{left}\n{right}\n</TR>")
        return f"{name} [shape=none, border=0, label=<\n" + "\n".join([header, *rows, "</TABLE>"]) + "\n>];"

    return _NODE.sub(node, dot)


def station_figure_path(out: Path, station: str) -> Path:
    """Where the figure of ``station`` goes, beside the top-level figure ``out``."""
    return out.with_name(f"{out.stem}_{station}{out.suffix}")


def _render(dot: str, out: Path) -> Path:
    if out.suffix not in (".svg", ".png"):
        return write_text(out, dot)
    options = ["-Tsvg"] if out.suffix == ".svg" else ["-Tpng", "-Gdpi=80"]
    with atomic_path(out) as temporary:
        done = subprocess.run(["dot", *options, "-o", str(temporary)], input=dot.encode(), capture_output=True)
        if done.returncode != 0:
            raise OutputError(f"Graphviz dot failed on {out}: {done.stderr.decode(errors='replace').strip()}")
    return out


def write_diagrams(scenario: Scenario, out, *, force: bool = False) -> list[Path]:
    """Writes the top-level figure to ``out`` and one per station beside it; returns the paths.
    An .svg or .png ``out`` without Graphviz installed becomes .dot (every path is checked first)."""
    requested = Path(check_output_file(out, "--out", force=force))
    graphviz = shutil.which("dot") is not None
    top = requested if graphviz or requested.suffix not in (".svg", ".png") else requested.with_suffix(".dot")
    paths = [top] + [station_figure_path(top, station) for station in STATIONS]
    for path in paths:
        check_output_file(path, "--out", force=force)
    handles = build_teleop_diagram(scenario, log=False)
    dots = [hide_unconnected_ports(handles.diagram.GetGraphvizString(max_depth=1))]
    dots += [hide_unconnected_ports(handles.stations[station].GetGraphvizString(max_depth=1)) for station in STATIONS]
    return [_render(dot, path) for dot, path in zip(dots, paths)]
