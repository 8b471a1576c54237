"""The README's Python example runs as written (it needs the SDD test split)."""

import re
from pathlib import Path

import torch

ROOT = Path(__file__).resolve().parents[1]


def readme_python_example() -> str:
    """The one ```python block of the README's "From Python" section."""
    text = (ROOT / "README.md").read_text()
    section = text.split("\n## From Python\n", 1)[1].split("\n## ", 1)[0]
    blocks = re.findall(r"```python\n(.*?)```", section, flags=re.S)
    assert len(blocks) == 1, "the From Python section should hold exactly one python block"
    return blocks[0]


def test_readme_example_is_five_lines():
    assert len(readme_python_example().strip().splitlines()) == 5


def test_readme_python_example_runs(monkeypatch, capsys):
    torch.set_num_threads(1)
    monkeypatch.delenv("LRVQ_DATA", raising=False)  # as a new user: the embedded SDD
    namespace: dict = {}
    exec(compile(readme_python_example(), "README.md", "exec"), namespace)
    forecast, scenes = namespace["forecast"], namespace["scenes"]
    assert forecast.positions.shape[:3] == (10, scenes.scenes.past.shape[1], 20)
    assert forecast.positions.shape[3:] == (12, 2) and forecast.unit == "px" and forecast.coherent
    out = capsys.readouterr().out
    assert "sdd (test:" in out and "in 10 scenes" in out and "lrvq N=K=20 (K=20) joint" in out
