"""bench/plot_val_rows.py: compare_on_val.py rows plotted against a sampler knob."""

import importlib.util
import json
import subprocess
import sys
from pathlib import Path

import pytest

SCRIPT = Path(__file__).resolve().parents[2] / "bench" / "plot_val_rows.py"


@pytest.fixture(scope="module")
def plot():
    spec = importlib.util.spec_from_file_location("plot_val_rows", SCRIPT)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    return module


def _rows_file(path, rows):
    """A compare_on_val.py --out file whose rows hold (guidance, ade, fde) at horizon 4.8."""
    path.write_text(json.dumps({"rows": [
        {"guidance": g, "steps": 20, "results": {"unit": "px", "horizons": {"4.8": {"ade": a, "fde": f}}}}
        for g, a, f in rows]}))
    return path


def test_rows_of_several_files_are_one_series_sorted_by_the_knob(plot, tmp_path):
    a = _rows_file(tmp_path / "a.json", [(3.0, 9.7, 17.3), (1.0, 8.2, 13.4)])
    b = _rows_file(tmp_path / "b.json", [(1.5, 8.4, 14.2)])
    xs, ade, fde, horizon, unit = plot.series([a, b], "guidance", None)
    assert (xs, ade, fde, horizon, unit) == ([1.0, 1.5, 3.0], [8.2, 8.4, 9.7], [13.4, 14.2, 17.3], "4.8", "px")
    with pytest.raises(SystemExit, match="no 'temperature'"):
        plot.series([a], "temperature", None)
    with pytest.raises(SystemExit, match="no horizon 3.2"):
        plot.series([a], "guidance", "3.2")


def test_the_script_writes_the_png_or_nothing(tmp_path):
    a = _rows_file(tmp_path / "a.json", [(1.0, 8.2, 13.4), (2.0, 8.5, 14.0)])
    out = tmp_path / "img" / "g.png"
    r = subprocess.run([sys.executable, str(SCRIPT), f"G={a}", "--output", str(out)], capture_output=True, text=True,
                       timeout=120)
    assert r.returncode == 0 and out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n"
    bad = tmp_path / "bad.png"
    r = subprocess.run([sys.executable, str(SCRIPT), f"G={a}", "--x", "speed", "--output", str(bad)],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode != 0 and "no 'speed'" in r.stderr and not bad.exists()


def test_rows_at_one_knob_value_are_averaged_and_where_filters_rows(plot, tmp_path):
    seed0 = tmp_path / "s0.json"
    seed0.write_text(json.dumps({"rows": [
        {"steps": 20, "temperature": 0.8, "results": {"unit": "px", "horizons": {"4.8": {"ade": 8.0, "fde": 13.0}}}},
        {"steps": 20, "temperature": 1.0, "results": {"unit": "px", "horizons": {"4.8": {"ade": 9.0, "fde": 14.0}}}}]}))
    seed1 = tmp_path / "s1.json"
    seed1.write_text(json.dumps({"rows": [
        {"steps": 20, "temperature": 0.8, "results": {"unit": "px", "horizons": {"4.8": {"ade": 8.2, "fde": 13.4}}}},
        {"steps": 40, "temperature": 0.8, "results": {"unit": "px", "horizons": {"4.8": {"ade": 8.1, "fde": 13.1}}}}]}))
    xs, ade, fde, _, _ = plot.series([seed0, seed1], "steps", None, {"temperature": 0.8})
    assert xs == [20.0, 40.0] and ade == pytest.approx([8.1, 8.1]) and fde == pytest.approx([13.2, 13.1])
    xs, ade, _, _, _ = plot.series([seed0], "steps", None)  # no filter: both temperatures averaged
    assert xs == [20.0] and ade == pytest.approx([8.5])
    with pytest.raises(SystemExit, match="no rows"):
        plot.series([seed0], "steps", None, {"temperature": 0.5})
    assert plot.parse_where(["temperature=0.8", "guidance=1"]) == {"temperature": 0.8, "guidance": 1.0}
    for bad in ("temperature", "temperature=warm", "=1"):
        with pytest.raises(SystemExit, match="KEY=NUMBER"):
            plot.parse_where([bad])
