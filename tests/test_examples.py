"""The example scripts still run and do what they say."""

import importlib.util
from pathlib import Path

import pytest

EXAMPLES = Path(__file__).resolve().parents[1] / "examples"


def load(name: str):
    spec = importlib.util.spec_from_file_location(name, EXAMPLES / f"{name}.py")
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


@pytest.mark.slow
def test_tune_gains_flies_every_point_with_its_gains(capsys):
    rows = load("tune_gains").main(["paper", "--runs", "2", "--duration", "1.5",
                                    "--a", "controller.lambda.0,controller.lambda.2=1,3",
                                    "--b", "controller.q.0=6"])
    assert [(r["a"], r["b"]) for r in rows] == [(1.0, 6.0), (3.0, 6.0)]
    assert all(r["success"] == 1.0 for r in rows)
    assert rows[0]["p50"] != pytest.approx(rows[1]["p50"], rel=1e-3)  # the gains were applied
    out = capsys.readouterr().out
    assert "4 flights of paper" in out and out.count("| 6 |") == 2
