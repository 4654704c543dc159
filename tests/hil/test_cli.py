"""``twin hil`` on the command line: bad input, a controller that never comes or vanishes, a soft real-time run."""
from __future__ import annotations

import json
import socket
import threading

import pytest

from .conftest import PARAMS, SCN, controller, shm_url


@pytest.mark.parametrize("url,says", [("tcp://127.0.0.1:5000", "unknown scheme 'tcp'"),
                                      ("udp://127.0.0.1:70000", "outside 1..65535"),
                                      ("udp://127.0.0.1:0", "outside 1..65535"),
                                      ("shm://", "needs a name"),
                                      ("shm://../etc/x", "letters, digits"),
                                      ("udp://my-board:4000", "not an IPv4 address")])
def test_bad_controller_url_is_one_line_exit_2_nothing_written(tmp_path, capsys, url, says):
    from twin.cli import main
    assert main(["hil", str(SCN / "smoke.toml"), "--controller", url, "--out", str(tmp_path / "out")]) == 2
    lines = capsys.readouterr().err.strip().splitlines()
    assert len(lines) == 1 and says in lines[0] and "--controller" in lines[0], lines
    assert not (tmp_path / "out").exists()


def _main(capsys, *args):
    """``twin`` in this process (shares its compiled kernel with the other tests): (exit code, stderr lines)."""
    from twin.cli import main
    code = main(list(args))
    return code, capsys.readouterr().err.strip().splitlines()


def test_controller_that_never_connects(tmp_path, capsys):
    out = tmp_path / "out"
    code, err = _main(capsys, "hil", str(SCN / "smoke.toml"), "--controller", "shm://nobody-listens-here",
                      "--connect-s", "1", "--out", str(out), "--quiet")
    assert code == 2
    assert err[-1] == ("error: no controller is listening at shm://nobody-listens-here "
                                                 "(waited 1.0 s)")
    assert not out.exists()


def test_peer_speaking_another_protocol_version(tmp_path, capsys):
    """A peer that answers the handshake in protocol version 2: one line, exit 2, nothing written."""
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    sock.settimeout(120)
    port = sock.getsockname()[1]

    def peer():
        try:
            data, addr = sock.recvfrom(2048)
            ack = bytearray(52)
            ack[0:4] = b"AMBH"
            ack[4] = 2        # another version
            ack[5] = 0x81
            ack[8:12] = data[8:12]
            sock.sendto(bytes(ack), addr)
        except OSError:
            pass

    th = threading.Thread(target=peer, daemon=True)
    th.start()
    out = tmp_path / "out"
    code, err = _main(capsys, "hil", str(SCN / "smoke.toml"), "--controller", f"udp://127.0.0.1:{port}", "--out",
                      str(out), "--quiet", "--connect-s", "120")
    sock.close()
    assert code == 2
    assert err[-1] == ("error: the controller speaks HIL protocol version 2, the twin "
                                                 "speaks version 1")
    assert not out.exists()


def test_vanishing_controller_leaves_a_complete_log_and_exit_2(tmp_path, capsys):
    from twin.runlog import read_log
    url = shm_url()
    out = tmp_path / "out"
    with controller(url, PARAMS / "pid_runup_low_speed.toml", "--fault", "stop@2000"):
        code, err = _main(capsys, "hil", str(SCN / "smoke.toml"), "--controller", url, "--out", str(out), "--quiet",
                          "--trip-ticks", "5", "--vanish-s", "0.5", "--lockstep-timeout-s", "0.1", "--connect-s", "120")
    assert code == 2
    assert err[-1].startswith(f"error: the controller at {url} is lost")
    h = json.loads((out / "smoke.hil.json").read_text())
    ticks, trace = read_log(out / "smoke.hil.mcap", "hil_trace")
    _, duty = read_log(out / "smoke.hil.mcap", "duty")
    assert len(ticks) == len(duty) == h["stop_tick"] + 1 and ticks[-1] == h["stop_tick"]
    assert int((trace[:, 0] & 1).sum()) == h["on_time"] == 2000


def test_lockstep_run_writes_the_view_layer_from_the_live_data(tmp_path, capsys):
    """A complete lockstep run (0.1 s of smoke) writes its view layer from the data collected during the run,
    the same entities and rows as building it from the log (``build_view_layer``)."""
    from tests.runlog.test_liveview import rrd_content
    from twin.runlog.viewlayer import build_view_layer
    url = shm_url()
    out = tmp_path / "out"
    with controller(url, PARAMS / "pid_runup_low_speed.toml"):
        code, err = _main(capsys, "hil", str(SCN / "smoke.toml"), "--controller", url, "--out", str(out),
                          "--seconds", "0.1", "--connect-s", "120")
    assert code == 0, err
    assert not any("built from the log" in line for line in err), err
    ref = build_view_layer(out / "smoke.hil.mcap", tmp_path / "ref.view.rrd", progress=lambda _: None)
    live = rrd_content(out / "smoke.hil.view.rrd")
    assert len(live) > 40 and live == rrd_content(ref)
