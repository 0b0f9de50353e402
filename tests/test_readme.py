"""The README's Python example runs as written, on simulated detections and a small prior."""
import os
import re
from pathlib import Path

import numpy as np

from tracker.cli import main
from tracker.io import save_npz
from tracker.synthetic import generate, make_subject

README = Path(__file__).resolve().parents[1] / "README.md"


def test_the_readme_python_example_runs(tmp_path, capsys):
    blocks = re.findall(r"```python\n(.*?)```", README.read_text(), flags=re.S)
    assert len(blocks) == 1, "the README should hold one Python example"
    rec = tmp_path / "walk.npz"
    save_npz(generate(make_subject(11), "walk", 1.0, 30.0, np.random.default_rng(0)), rec)
    assert main(["simulate", str(rec), "--frames", "20", "--out", str(tmp_path / "sim")]) == 0
    # the example loads "limbs.npz": a small prior under that name keeps the test fast
    assert main(["fit", "--prior", "local", "--subjects", "synth_00", "--out", str(tmp_path / "limbs.npz")]) == 0
    capsys.readouterr()
    cwd = os.getcwd()
    try:
        os.chdir(tmp_path)
        exec(compile(blocks[0], str(README), "exec"), {})
    finally:
        os.chdir(cwd)
    assert "(20, 15, 3)" in capsys.readouterr().out
