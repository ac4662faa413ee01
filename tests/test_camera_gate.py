"""The live console's camera gate (stations/cameras.py FrameOnDemand, ConsoleServer.wants_frames).

The reference is Drake's own ZeroOrderHold of the same image: with the gate open the held frames are
the ZeroOrderHold's at every sample; closed, the image is never computed (the renderer is not asked).
"""

import numpy as np
from pydrake.common.value import AbstractValue
from pydrake.systems.analysis import Simulator
from pydrake.systems.framework import DiagramBuilder, LeafSystem
from pydrake.systems.primitives import ZeroOrderHold
from pydrake.systems.sensors import ImageRgba8U

from drake_baxter.stations.cameras import FrameOnDemand

PERIOD = 0.05


class TimeImage(LeafSystem):
    """An 8 x 4 image whose pixels encode the time (a stand-in for a render); counts its calcs."""

    def __init__(self):
        super().__init__()
        self.calcs = 0
        self.DeclareAbstractOutputPort(
            "image",
            lambda: AbstractValue.Make(ImageRgba8U(8, 4)),
            self._calc,
            prerequisites_of_calc={self.time_ticket()},
        )

    def _calc(self, context, output):
        self.calcs += 1
        image = output.get_mutable_value()
        image.mutable_data[:] = int(round(context.get_time() * 1000)) % 251


def _diagram(wanted):
    builder = DiagramBuilder()
    source = builder.AddSystem(TimeImage())
    blank = AbstractValue.Make(ImageRgba8U(8, 4))
    zoh = builder.AddSystem(ZeroOrderHold(PERIOD, blank))
    gated = builder.AddSystem(FrameOnDemand(PERIOD, blank, wanted))
    builder.Connect(source.get_output_port(), zoh.get_input_port())
    builder.Connect(source.get_output_port(), gated.GetInputPort("image"))
    return builder.Build(), source, zoh, gated


def test_an_open_gate_holds_the_zero_order_holds_frames():
    """Gate always open: at every time the held frame is byte for byte Drake's ZeroOrderHold's."""
    diagram, _, zoh, gated = _diagram(lambda: True)
    simulator = Simulator(diagram)
    context = simulator.get_context()
    for k in range(1, 30):
        simulator.AdvanceTo(0.013 * k)
        a = zoh.get_output_port().Eval(zoh.GetMyContextFromRoot(context)).data
        b = gated.GetOutputPort("image").Eval(gated.GetMyContextFromRoot(context)).data
        np.testing.assert_array_equal(a, b)
    frames = gated.GetOutputPort("frames").Eval(gated.GetMyContextFromRoot(context))[0]
    assert frames == int(context.get_time() / PERIOD) + 1  # t = 0 and every period since


def _lone(hold_of):
    """A TimeImage held by ``hold_of(blank)`` alone, simulated 1 s: (source, hold, hold's context)."""
    builder = DiagramBuilder()
    source = builder.AddSystem(TimeImage())
    hold = builder.AddSystem(hold_of(AbstractValue.Make(ImageRgba8U(8, 4))))
    builder.Connect(source.get_output_port(), hold.get_input_port(0))
    simulator = Simulator(builder.Build())
    simulator.AdvanceTo(1.0)
    return source, hold, hold.GetMyContextFromRoot(simulator.get_context())


def test_a_closed_gate_never_renders():
    """Gate closed: the image is never computed (a ZeroOrderHold computes it every period) and the held
    frame stays blank."""
    zoh_source, _, _ = _lone(lambda blank: ZeroOrderHold(PERIOD, blank))
    source, hold, context = _lone(lambda blank: FrameOnDemand(PERIOD, blank, lambda: False))
    assert zoh_source.calcs == 20 and source.calcs == 0  # t = 0, 0.05, ..., 0.95 (1.0 starts the next step)
    assert not hold.GetOutputPort("image").Eval(context).data.any()
    assert hold.GetOutputPort("frames").Eval(context)[0] == 0


def test_the_gate_samples_only_the_frames_wanted():
    """Gate open at every third frame time: those frames are sampled (the ZeroOrderHold's of then), the
    held frame kept in between."""
    ticks = []

    def wanted():
        ticks.append(None)
        return (len(ticks) - 1) % 3 == 0

    builder = DiagramBuilder()
    source = builder.AddSystem(TimeImage())
    hold = builder.AddSystem(FrameOnDemand(PERIOD, AbstractValue.Make(ImageRgba8U(8, 4)), wanted))
    builder.Connect(source.get_output_port(), hold.GetInputPort("image"))
    simulator = Simulator(builder.Build())
    context = hold.GetMyContextFromRoot(simulator.get_context())
    seen = []
    for k in range(12):
        simulator.AdvanceTo(k * PERIOD + 0.01)
        seen.append(int(hold.GetOutputPort("image").Eval(context).data[0, 0, 0]))
    # frames taken at k = 0, 3, 6, 9 (t = 0, 0.15, 0.30, 0.45 s -> 0, 150, 300 % 251, 450 % 251)
    assert seen == [0, 0, 0, 150, 150, 150, 49, 49, 49, 199, 199, 199]
    assert source.calcs == 4 and hold.GetOutputPort("frames").Eval(context)[0] == 4


def test_the_server_wants_frames_only_for_an_open_page():
    """wants_frames() is false with no page connected (nothing rendered for nobody)."""
    from drake_baxter.console.keyboard import ConsoleKeys
    from drake_baxter.console.server import ConsoleServer

    server = ConsoleServer(ConsoleKeys(["WASD"]), {"key_codes": []})
    assert server.wants_frames() is False


def test_the_bench_row_reports_both_rates_and_their_ratio():
    """The console's bench row names the two rates, their ratio and the load; none when not measured."""
    from drake_baxter.jobs.bench import _console_rows

    assert _console_rows(None) == []
    ((label, value, ratio),) = _console_rows(
        {"seconds": 10.0, "gated_rate": 0.52, "every_frame_rate": 0.26, "ratio": 2.0, "load_average": [16.4, 18.6]}
    )
    assert "no page (10 s)" in label and value == "0.52 / 0.26 of real time" and ratio == "2.00x (load 16.4 to 18.6)"
