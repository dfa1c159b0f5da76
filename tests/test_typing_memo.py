"""engine/typing_memo.py: numba's function-type resolution memoised changes no compiled code."""

from __future__ import annotations

import json
import os
import subprocess
import sys

import pytest

CHILD = r"""
import hashlib, json
from quadsmc.engine import typing_memo
from quadsmc.engine.fill import kernels as engine_kernels
from quadsmc.engine.generate import compile_generated, program_for, run_generated
from quadsmc.scenario import load_scenario
from quadsmc.sim import build
sc = load_scenario("paper", ["simulation.duration=0.2", "metrics.settle_time=0.1",
                             "controller={kind='pid'}", "estimator.kind='true_state'"])
flight = build(sc, engine_kernels())
gen = program_for(flight)
kernels = compile_generated(gen, "numba")  # the memo is numba's; native does not type
rec, _ = run_generated(flight, gen, kernels)
(ir,) = kernels[0].inspect_llvm().values()
(asm,) = kernels[0].inspect_asm().values()
print(json.dumps({"on": typing_memo._installed, **typing_memo.stats(),
                  "ir": hashlib.sha256(ir.encode()).hexdigest(),
                  "asm": hashlib.sha256(asm.encode()).hexdigest(),
                  "X": hashlib.sha256(rec["X"].tobytes()).hexdigest()}))
"""


def _compile_in_child(memo: bool, cache: str) -> dict:
    env = {**os.environ, "QUADSMC_CACHE_DIR": cache, "QUADSMC_TYPING_MEMO": "1" if memo else "0"}
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True,
                         timeout=600)
    assert out.returncode == 0, out.stderr[-2000:]
    return json.loads(out.stdout.strip().splitlines()[-1])


@pytest.mark.slow
def test_the_typing_memo_leaves_the_kernels_llvm_ir_and_machine_code_unchanged(tmp_path) -> None:
    """A generated kernel (the PID on the true state: 748 statements) compiled from an empty
    cache in two processes, numba as it comes and with the memo: the same LLVM IR and the same
    assembly, to the character, and the same flight; the memo answered most of the typing."""
    off = _compile_in_child(False, str(tmp_path / "off"))
    on = _compile_in_child(True, str(tmp_path / "on"))
    assert not off["on"] and off["hits"] == off["entries"] == 0
    assert on["on"] and on["hits"] > 5 * on["entries"] > 0, on
    assert on["ir"] == off["ir"] and on["asm"] == off["asm"] and on["X"] == off["X"]
