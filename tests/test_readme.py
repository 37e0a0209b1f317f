"""The README's Python examples run as written (only their output folder is moved to a
temporary one) and give what a reader expects of them: a completed run that conserves energy,
and a notched plate that cracks."""

from __future__ import annotations

import re
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def _blocks() -> list[str]:
    text = (ROOT / "README.md").read_text(encoding="utf-8")
    return re.findall(r"```python\n(.*?)```", text, flags=re.S)


def test_readme_python_examples_run(tmp_path, monkeypatch, capsys):
    blocks = _blocks()
    assert len(blocks) == 2 and all("import mca_fem as mf" in b for b in blocks)
    monkeypatch.chdir(ROOT)
    case = {}
    exec(blocks[0].replace('"results/', f'"{tmp_path}/').replace("overwrite=True",
                                                                 "overwrite=True, progress=False"),
         case)
    s = case["result"].summary
    assert case["result"].status == "completed" and s["mode"] == "mca"
    assert abs(s["residual_over_input"]) < 1e-3  # the energy book closes (measured 2.6e-5)
    engine = {}
    exec(blocks[1], engine)
    solver = engine["solver"]
    # the notch's root at x = 6 mm cracks: broken pairs there, the plate in more than one piece
    assert solver.damage().max() > 0 and solver.fragments().max() + 1 >= 2
    x = solver.state.x[solver.damage() > 0]
    assert np.all(x[:, 0] > 5e-3)  # no damage behind the notch root
    capsys.readouterr()
