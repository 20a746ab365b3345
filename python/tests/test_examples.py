"""The examples run (all but the quickstart, which trains the full default model)."""

import importlib.util
import pathlib
import re
import subprocess
import sys

EXAMPLES = pathlib.Path(__file__).resolve().parent.parent / "examples"


def run(script, *args, cwd):
    done = subprocess.run([sys.executable, str(EXAMPLES / script), *map(str, args)], cwd=cwd, capture_output=True, text=True, timeout=600)
    assert done.returncode == 0, done.stderr
    return done.stdout


def test_se3hamdl_arrays(tmp_path):
    out = run("se3hamdl_arrays.py", cwd=tmp_path)
    assert "(18, 6, 24, 24)" in out and (tmp_path / "se3hamdl.mcap").exists()


def test_torch_weights(trained, tmp_path):
    _, _, run_dir = trained
    out = run("torch_weights.py", run_dir, cwd=tmp_path)
    assert "NumPy reference of the weights matches" in out
    # With torch installed the PyTorch module must load the weights and match; without it the
    # example says it skipped that half (CI has no torch: PyPI's wheel brings ~5 GB of CUDA).
    if importlib.util.find_spec("torch") is None:
        assert "torch is not installed" in out
    else:
        assert "PyTorch module matches hamnav's learned J^-1(q)" in out


def test_bench_dynamics(trained, tmp_path):
    _, _, run_dir = trained
    out = run("bench_dynamics.py", run_dir, cwd=tmp_path)
    m = re.search(r"10000 states: Python ([0-9.]+) ms, Rust ([0-9.]+) ms, ratio ([0-9.]+)", out)
    assert m, out
    assert float(m.group(1)) > 0 and float(m.group(2)) > 0
