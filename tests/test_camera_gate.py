"""The live console's camera gate: ConsoleServer.wants_frames and the bench's row of the gate.

The gate's schedule (what RemoteCameras asks for, and when) is tests/test_remote_cameras.py's.
"""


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
