"""``taichi-sail views``: writes the three drawings as SVG and PNG; bad input exits 2."""

import struct
import subprocess
import sys
import xml.etree.ElementTree as ET

import pytest

from taichi_sail.cli.views import main


def png_size(path):
    data = path.read_bytes()
    assert data[:8] == b"\x89PNG\r\n\x1a\n"
    return struct.unpack(">II", data[16:24])


def test_views_writes_svg_and_png(tmp_path, capsys):
    pytest.importorskip("cairosvg", reason="PNG output needs CairoSVG (and Debian's libcairo2)")
    out = tmp_path / "views"
    assert main(["--length", "10", "--target", "50,-80", "--out", str(out)]) == 0
    for stem in ("side", "front", "top"):
        root = ET.parse(out / f"{stem}.svg").getroot()
        assert root.get("data-view") == stem
        w, h = png_size(out / f"{stem}.png")
        assert (w, h) == (2 * int(root.get("width")), 2 * int(root.get("height")))  # --png-scale 2
    side = ET.parse(out / "side.svg").getroot()
    assert float(side.get("data-length-m")) == 10.0
    assert "wrote side.svg" in capsys.readouterr().out


def test_views_no_png(tmp_path):
    assert main(["--no-png", "--out", str(tmp_path)]) == 0
    assert sorted(p.name for p in tmp_path.iterdir()) == ["front.svg", "side.svg", "top.svg"]


@pytest.mark.parametrize("args,needle", [
    (["--length", "20"], "length: 20.0 is not accepted; expected a number in [5, 12]"),
    (["--target", "2000,0"], "--target"),
    (["--wind-dir-std", "2"], "wind_dir_std"),
])
def test_views_bad_input_exits_2_without_traceback_and_writes_nothing(tmp_path, args, needle):
    out = tmp_path / "none"
    proc = subprocess.run([sys.executable, "-m", "taichi_sail.cli.views", *args, "--out", str(out)],
                          capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2
    assert needle in proc.stderr and "Traceback" not in proc.stderr
    assert not out.exists()


def test_views_is_a_taichi_sail_subcommand():
    from taichi_sail.cli.main import build_parser

    parser = build_parser()
    args = parser.parse_args(["views", "--out", "x", "--length", "6"])
    assert args.length == 6.0 and args.func.__module__ == "taichi_sail.cli.views"
